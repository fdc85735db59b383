"""Run a whole study: draw the design, execute it in chunks, compute the measures, write Parquet and the report."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from pcnl_rig.analysis.sensitivity.execute import ProgressCallback, execute
from pcnl_rig.analysis.sensitivity.findings import FindingCheck, check_findings
from pcnl_rig.analysis.sensitivity.measures import compute_measures
from pcnl_rig.analysis.sensitivity.report import write_report
from pcnl_rig.analysis.sensitivity.sampling import draw_samples, draw_sobol_samples
from pcnl_rig.analysis.sensitivity.scenarios import resolve_base
from pcnl_rig.analysis.sensitivity.sobol import sobol_indices
from pcnl_rig.analysis.sensitivity.spec import StudySpec, param_name
from pcnl_rig.errors import RigError
from pcnl_rig.validation import validate

if TYPE_CHECKING:
    from distributed import Client


@dataclass
class StudyResult:
    """Everything a study produced.

    ``samples`` holds the Monte Carlo (or grid) design; ``outputs`` its outputs, row-aligned; ``measures`` the long
    table of the seven correlation measures; ``sobol`` the Sobol' indices (``None`` unless enabled);
    ``wall_s`` the wall time of each stage in seconds; ``files`` what was written where.
    """

    spec: StudySpec
    samples: pd.DataFrame
    outputs: pd.DataFrame
    measures: pd.DataFrame
    checks: list[FindingCheck]
    sobol: pd.DataFrame | None = None
    sobol_samples: pd.DataFrame | None = None
    sobol_outputs: pd.DataFrame | None = None
    wall_s: dict[str, float] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)
    where: str = "local"

    @property
    def parameters(self) -> list[str]:
        """Names of the varied parameters."""
        return [param_name(p) for p in self.spec.varied]


def run_study(spec: StudySpec, *, client: Client | None = None, chunk_size: int | None = None,
              on_progress: ProgressCallback | None = None, base: Any = None) -> StudyResult:
    """Run a study end to end (no files written; see :func:`write_results`).

    :param client: a Dask client to run the chunks on; ``None`` runs locally.
    :param chunk_size: rows per chunk (default: the spec's).
    :param on_progress: called after every chunk with (rows done, rows in total) — over both designs when Sobol
        indices are on.
    :param base: base model parameters; default resolved from the spec's ``[model]`` table.
    :raises RigError: if the scenario fails; ConfigError for a bad parameter path or output name.
    """
    wall: dict[str, float] = {}
    t0 = time.perf_counter()
    if base is None:
        base = resolve_base(spec.model, spec.scenario)
    design = draw_samples(spec)
    sobol_design = draw_sobol_samples(spec) if spec.sobol.enabled else None
    wall["sampling"] = time.perf_counter() - t0
    total = len(design) + (len(sobol_design) if sobol_design is not None else 0)

    def progress(offset: int) -> ProgressCallback | None:
        if on_progress is None:
            return None
        return lambda done, _n: on_progress(offset + done, total)

    t1 = time.perf_counter()
    outputs = execute(spec, design, base, chunk_size=chunk_size, client=client, on_progress=progress(0))
    sobol_outputs = None
    if sobol_design is not None:
        sobol_outputs = execute(spec, sobol_design, base, chunk_size=chunk_size, client=client,
                                on_progress=progress(len(design)))
    wall["execution"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    params = [param_name(p) for p in spec.varied]
    measures = compute_measures(design, outputs, params)
    sobol = sobol_indices(spec, sobol_outputs) if sobol_outputs is not None else None
    checks = check_findings(spec, measures, outputs)
    wall["analysis"] = time.perf_counter() - t2
    wall["total"] = time.perf_counter() - t0
    return StudyResult(spec=spec, samples=design, outputs=outputs, measures=measures, checks=checks, sobol=sobol,
                       sobol_samples=sobol_design, sobol_outputs=sobol_outputs, wall_s=wall,
                       where="local" if client is None else f"Dask at {client.scheduler_info().get('address', '?')}")


def _write_parquet(frame: pd.DataFrame, path: Path, meta: dict[str, str]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(frame, preserve_index=True)
    merged = dict(table.schema.metadata or {})
    merged.update({k.encode(): v.encode() for k, v in meta.items()})
    try:
        pq.write_table(table.replace_schema_metadata(merged), path)
    except OSError as err:
        raise RigError(f"cannot write {path} ({err})") from err


def write_results(result: StudyResult, out_dir: str | Path, *, report: bool = True) -> dict[str, Path]:
    """Write ``samples.parquet`` (parameters and outputs, one row per sample), ``measures.parquet``,
    ``sobol.parquet`` (if computed) and, with ``report``, ``report.html`` plus one PNG per plot.

    The study spec travels in each Parquet file's metadata (key ``pcnl_rig.sweep``), so a file alone says how it
    was made.

    :raises RigError: if the directory or a file cannot be written.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RigError(f"cannot create output directory {out} ({err})") from err
    meta = {"pcnl_rig.sweep": result.spec.model_dump_json(), "pcnl_rig.wall_s": json.dumps(result.wall_s)}
    files: dict[str, Path] = {}
    frames = [pd.concat([result.samples, result.outputs], axis=1).reset_index().assign(design="monte_carlo")]
    if result.sobol_samples is not None and result.sobol_outputs is not None:
        frames.append(pd.concat([result.sobol_samples, result.sobol_outputs], axis=1).reset_index()
                      .assign(design="sobol"))
    files["samples"] = out / "samples.parquet"
    _write_parquet(pd.concat(frames, ignore_index=True), files["samples"], meta)
    files["measures"] = out / "measures.parquet"
    _write_parquet(result.measures, files["measures"], meta)
    if result.sobol is not None:
        files["sobol"] = out / "sobol.parquet"
        _write_parquet(result.sobol, files["sobol"], meta)
    if report:
        files.update(write_report(result, out))
    result.files.update(files)
    return files


def load_samples(path: str | Path) -> tuple[pd.DataFrame, StudySpec]:
    """Read a ``samples.parquet`` written by :func:`write_results`, with the spec that made it."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    meta = table.schema.metadata or {}
    raw = meta.get(b"pcnl_rig.sweep")
    if raw is None:
        raise RigError(f"{path}: not a pcnl-rig sweep file (no 'pcnl_rig.sweep' metadata)")
    spec = validate(StudySpec, json.loads(raw), f"{path} (metadata)")
    return table.to_pandas(), spec
