"""Sensitivity analysis of the needle–tissue model: Monte Carlo (and grid) studies, in full and fast.

A study is a TOML file (:func:`load_spec`); :func:`run_study` draws every sample up front from the seed, runs them in
chunks through the model's batch scenarios — here or on a Dask cluster, with identical results — and computes the
thesis' seven correlation measures (and SALib Sobol' indices when asked); :func:`write_results` writes Parquet files
and a self-contained HTML report that checks the thesis' findings point by point.
"""

from __future__ import annotations

from pcnl_rig.analysis.sensitivity.execute import chunk_bounds, dask_client, execute, run_chunk
from pcnl_rig.analysis.sensitivity.findings import FindingCheck, check_findings
from pcnl_rig.analysis.sensitivity.measures import compute_measures, measure_matrix, measures_for_output
from pcnl_rig.analysis.sensitivity.sampling import design_size, draw_samples, draw_sobol_samples
from pcnl_rig.analysis.sensitivity.sobol import sobol_indices
from pcnl_rig.analysis.sensitivity.spec import MEASURES, StudySpec, load_spec
from pcnl_rig.analysis.sensitivity.study import StudyResult, load_samples, run_study, write_results

__all__ = [
    "MEASURES",
    "FindingCheck",
    "StudyResult",
    "StudySpec",
    "check_findings",
    "chunk_bounds",
    "compute_measures",
    "dask_client",
    "design_size",
    "draw_samples",
    "draw_sobol_samples",
    "execute",
    "load_samples",
    "load_spec",
    "measure_matrix",
    "measures_for_output",
    "run_chunk",
    "run_study",
    "sobol_indices",
    "write_results",
]
