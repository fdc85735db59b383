"""Options and helpers shared by ``pcnl-rig compare`` and ``pcnl-rig fit``: checking the outputs, loading runs (MCAP
or CSV) and which of them to use, the segmentation thresholds and printing tables."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pcnl_rig.analysis.cli_options import CSV_HELP, add_run_options  # noqa: F401  (re-exported)
from pcnl_rig.analysis.csv_import import CsvMapping, load_any
from pcnl_rig.analysis.phases import SegmentOptions
from pcnl_rig.analysis.reference import table_columns, table_rows
from pcnl_rig.analysis.trace import NeedleTrace, RunLike, file_stem, trace_from_run
from pcnl_rig.errors import ConfigError
from pcnl_rig.recording.loader import Run
from pcnl_rig.recording.recorder import RunStatus

#: The status a trial must have ended with to be used without ``--include-failed``.
SUCCESS: RunStatus = "success"

#: The line that says which way every Δ column of the tables points.
DELTA_SIGN = "Δ = predicted − measured"


def segment_options(args: argparse.Namespace) -> SegmentOptions:
    """:raises ConfigError: for a non-positive threshold."""
    for name in ("contact_threshold", "puncture_drop", "puncture_window", "knee_window"):
        v = getattr(args, name)
        if v is None and name in ("contact_threshold", "puncture_drop"):
            continue  # automatic: the noise band
        if not (isinstance(v, float) and math.isfinite(v) and v > 0):
            raise ConfigError(f"--{name.replace('_', '-')} = {v!r}: must be a positive number")
    if args.knee is not None and not (0.0 < args.knee < 1.0):
        raise ConfigError(f"--knee = {args.knee!r}: must lie between 0 and 1 (the slope ratio)")
    return SegmentOptions(contact_threshold_n=args.contact_threshold, puncture_drop_n=args.puncture_drop,
                          puncture_window_mm=args.puncture_window, knee_ratio=args.knee,
                          knee_window_mm=args.knee_window)


def prepare_output(path: Path, option: str, *, folder: bool) -> None:
    """Check, before any run is loaded, that ``path`` (a file, or with ``folder`` a directory) can be written, and
    create its missing parent folders: a location that cannot take the output must not cost a whole fit first.

    :raises ConfigError: the location is taken by the other kind (a folder where the file goes, a file where a
        folder goes or on the way to it) or cannot be created or written.
    """
    if folder and path.exists() and not path.is_dir():
        raise ConfigError(f"{option} {path}: is a file, not a folder")
    if not folder and path.is_dir():
        raise ConfigError(f"{option} {path}: is a folder, not a file")
    parent = path.parent
    existing = next((q for q in (parent, *parent.parents) if q.exists()), None)
    if existing is not None and not existing.is_dir():
        raise ConfigError(f"{option} {path}: {existing} is a file, not a folder")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"{option} {path}: cannot create the folder {parent} ({err.strerror or err})") from err
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {path}: the folder {parent} is not writable")
    if path.exists() and not os.access(path, os.W_OK | (os.X_OK if folder else 0)):
        raise ConfigError(f"{option} {path}: exists and is not writable")


@dataclass(frozen=True)
class TrialStatus:
    """How a trial ended, as its recording (or its series index) says; ``status`` is None for a file that has no
    status to go by (an imported CSV, a recording written by another program)."""

    status: str | None
    reason: str = ""

    @property
    def successful(self) -> bool:
        """Used without ``--include-failed``: a trial that ended with success, or a file without a status."""
        return self.status is None or self.status == SUCCESS


def trial_status(run: Run, indexed: TrialStatus | None = None) -> TrialStatus:
    """The status of ``run``: its ``run_stop``'s; without one, the series index's (``indexed``), else "crashed" for
    a recording that did not close."""
    if (run.metadata.get("run_start") or {}).get("source") == "csv":
        return TrialStatus(None)  # the importer's run_stop says "success" for every file: it knows nothing
    stop = run.metadata.get("run_stop") or {}
    if isinstance(stop.get("status"), str) and stop["status"]:
        return TrialStatus(stop["status"], str(stop.get("reason") or ""))
    if indexed is not None and indexed.status:
        return indexed
    if run.crashed:
        return TrialStatus("crashed", run.recovery_note or "the recording did not close")
    return TrialStatus(None)


def excluded_row(label: str, st: TrialStatus) -> dict[str, str]:
    """A trial left out for its status, as listed in the tables and under ``excluded`` in ``--json``."""
    return {"trial": label, "status": st.status or "", "reason": st.reason}


def all_excluded_error(excluded: Sequence[dict[str, str]], what: str = "run") -> ConfigError:
    """The error when no run is left: which statuses were found, and the option that uses them."""
    counts = Counter(e["status"] or "no status" for e in excluded)
    found = ", ".join(f"{n} {s}" for s, n in counts.items())
    return ConfigError(f"every {what} was excluded: none ended with status success ({found}); --include-failed "
                       "uses them")


def excluded_notes(excluded: Sequence[dict[str, str]]) -> list[str]:
    """The trials left out, as notes of a report."""
    return [f"{e['trial']}: excluded — {e['status'] or 'no status'}: {e['reason']}" for e in excluded]


def print_excluded(excluded: Sequence[dict[str, str]], *, hint: bool = True) -> None:
    """The trials left out, before any result, so that nobody reads the results as covering them.

    :param hint: name ``--include-failed`` (not when it was given: what is left out then has no recording).
    """
    if excluded:
        why = " (--include-failed uses them)" if hint else ""
        print_table(f"excluded: {len(excluded)} trial(s) that did not end with success{why}", excluded,
                    (("trial", "trial"), ("status", "status"), ("reason", "reason")))


def expand_run_paths(paths: Sequence[Path], skipped: list[dict[str, str]] | None = None,
                     indexed: dict[Path, TrialStatus] | None = None) -> list[Path]:
    """RUN arguments as files: a series folder gives its trial recordings, a series ``index.csv`` the files it lists
    (beside it), a folder of series folders (``runs/``) the trials of every series in it; anything else is taken as
    it is.

    :param skipped: receives ``{"trial", "error", "status", "reason"}`` for each trial an index lists without a
        recording (aborted before it recorded anything), so that it is reported rather than silently left out.
    :param indexed: receives the status and reason the series index gives each file it lists.
    :raises ConfigError: for a folder with no trial recordings, or an index naming no file.
    """
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = _series_files(p, skipped, indexed)
            if not found:
                # A folder of series folders (one level down): every series in it, in name (= start time) order.
                for sub in sorted(q for q in p.iterdir() if q.is_dir()):
                    found.extend(_series_files(sub, skipped, indexed))
            if not found:
                raise ConfigError(f"{p}: a folder with no trial recordings (trial_*.mcap), no index.csv and no "
                                  "series folder holding them")
            out.extend(found)
        elif p.name.endswith(".csv") and p.is_file() and _is_index(p):
            listed = _from_index(p, skipped, indexed)
            if not listed:
                raise ConfigError(f"{p}: a series index that names no recording (column 'file' is empty)")
            out.extend(listed)
        else:
            out.append(p)
    return out


def _series_files(folder: Path, skipped: list[dict[str, str]] | None,
                  indexed: dict[Path, TrialStatus] | None) -> list[Path]:
    """The trial recordings of one series folder (its index's, else its ``trial_*.mcap``, else its ``*.mcap``)."""
    index = folder / "index.csv"
    found = _from_index(index, skipped, indexed) if index.is_file() else sorted(folder.glob("trial_*.mcap"))
    if not found:
        found = sorted(q for q in folder.glob("*.mcap") if q.name != "series.mcap")
    return found


def run_labels(paths: Sequence[Path]) -> list[str]:
    """A name per RUN for tables and reports: the file stem, with its folder in front where two stems are the same
    (the same protocol run twice in a day gives series with identical trial names)."""
    stems = [file_stem(p.name) for p in paths]
    count = Counter(stems)
    return [f"{p.parent.name}/{s}" if count[s] > 1 else s for p, s in zip(paths, stems, strict=True)]


def _is_index(path: Path) -> bool:
    with path.open(encoding="utf-8", errors="replace") as fh:
        head = fh.readline().strip().split(",")
    return "trial" in head and "file" in head


def _from_index(path: Path, skipped: list[dict[str, str]] | None = None,
                indexed: dict[Path, TrialStatus] | None = None) -> list[Path]:
    """The recordings a series index lists (rows of trials that recorded nothing have an empty ``file``)."""
    import csv

    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        status, reason = r.get("status") or "", r.get("reason") or ""
        if r.get("file"):
            if indexed is not None:
                indexed[path.parent / r["file"]] = TrialStatus(status or None, reason)
        elif skipped is not None:
            why = (status or "unknown status") + (f": {reason}" if reason else "")
            skipped.append({"trial": f"{path.parent.name}/trial {r.get('trial', '?')}",
                            "error": f"no recording ({why})", "status": status,
                            "reason": f"no recording ({reason})" if reason else "no recording"})
    return [path.parent / r["file"] for r in rows if r.get("file")]


def load_runs(paths: Sequence[Path], args: argparse.Namespace) -> list[Run]:
    """Load every RUN (MCAP or CSV) given on the command line."""
    mapping = CsvMapping.from_cli(args.csv_columns, args.units, args.force_sign)
    return [load_any(p, mapping) for p in paths]


def traces(runs: Sequence[RunLike]) -> list[NeedleTrace]:
    return [trace_from_run(r) for r in runs]


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, default=_default, allow_nan=False) + "\n")


def _default(o: Any) -> Any:
    if hasattr(o, "item"):
        return o.item()
    return str(o)


def print_table(title: str, rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str]]) -> None:
    """A rich table on stdout (wide when piped so nothing is cut)."""
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 200)
    table = Table(title=title, show_header=True, header_style="bold")
    for i, (_, head) in enumerate(columns):
        table.add_column(head, justify="left" if i == 0 else "right")
    for r in rows:
        table.add_row(*[_cell(r.get(k)) for k, _ in columns])
    console.print(table)


def _cell(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "–" if not math.isfinite(v) else f"{v:.4g}"
    return str(v)


def print_versus_line(result: dict[str, Any], title: str) -> None:
    """The model's errors beside the straight line's, per file and as medians, with the ratios model / line."""
    print_table(title, table_rows(result), table_columns())
    med = result["medians"]
    parts = [f"{k.removesuffix('_n').replace('_', ' ')} {v['ratio']:.2f}×" for k, v in med.items()
             if v["ratio"] is not None]
    print("median model / line: " + ", ".join(parts) + " (below 1: the model predicts better than the line)")
