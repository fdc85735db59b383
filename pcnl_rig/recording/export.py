"""Export a run to CSV or Parquet: one file per topic, plus the metadata and the attachments."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

from pcnl_rig.errors import RigError
from pcnl_rig.recording.loader import Run, load_run

ExportFormat = Literal["csv", "parquet"]


class ExportError(RigError):
    """A run could not be exported."""


def topic_file_stem(topic: str) -> str:
    """File name stem of a topic: ``/ft300/wrench`` → ``ft300_wrench``."""
    return topic.strip("/").replace("/", "_") or "root"


def export_run(run_or_path: Run | str | Path, out_dir: str | Path, fmt: ExportFormat = "csv", *,
               overwrite: bool = False) -> list[Path]:
    """Write each topic of a run to ``out_dir`` as ``<topic>.csv`` / ``.parquet`` (index ``t_s`` as a column).

    Also writes ``run_metadata.json`` (run_start, run_stop, status, recovery note) and the attachments under
    ``attachments/``.  Floats are written in their shortest round-trip form, so a CSV reloads to the same values.

    :returns: the files written.
    :raises ExportError: unknown format, or a file exists and ``overwrite`` is false.
    """
    if fmt not in ("csv", "parquet"):
        raise ExportError(f"export format {fmt!r} is not one of csv, parquet")
    run = run_or_path if isinstance(run_or_path, Run) else load_run(run_or_path)
    out = Path(out_dir)
    planned = [out / f"{topic_file_stem(topic)}.{fmt}" for topic in run.topics]
    planned.append(out / "run_metadata.json")
    planned += [out / "attachments" / Path(name).name for name in run.attachments]
    existing = [p for p in planned if p.exists()]
    if existing and not overwrite:
        raise ExportError(f"{existing[0]} already exists (and {len(existing) - 1} more): pass overwrite / --force "
                          f"or choose another directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        written: list[Path] = []
        for (_topic, df), target in zip(run.topics.items(), planned, strict=False):
            if fmt == "csv":
                df.to_csv(target, index=True)
            else:
                df.to_parquet(target, index=True)
            written.append(target)
        meta = {"path": str(run.path) if run.path else None, "status": run.status, "crashed": run.crashed,
                "recovery_note": run.recovery_note, "metadata": run.metadata,
                "channel_metadata": run.channel_metadata}
        target = out / "run_metadata.json"
        target.write_text(json.dumps(meta, indent=2, default=str) + "\n", encoding="utf-8")
        written.append(target)
        for name, data in run.attachments.items():
            target = out / "attachments" / Path(name).name
            target.parent.mkdir(exist_ok=True)
            target.write_bytes(data)
            written.append(target)
    except OSError as err:
        raise ExportError(f"cannot export to {out}: {err}") from err
    return written
