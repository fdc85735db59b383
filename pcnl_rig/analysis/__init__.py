"""Measured versus simulated force: CSV import, phase segmentation, comparison, fitting with confidence intervals,
held-out validation and self-contained HTML/PNG reports (docs/analysis.md).  Sensitivity sweeps live in
:mod:`pcnl_rig.analysis.sensitivity`.

Entry points: :func:`pcnl_rig.analysis.csv_import.import_csv`, :func:`pcnl_rig.analysis.compare.compare_run`,
:func:`pcnl_rig.analysis.fitting.fit_okamura`, :func:`pcnl_rig.analysis.validate.fit_and_validate`,
:func:`pcnl_rig.analysis.report.write_report`.  Submodules are imported on use (matplotlib, scipy and the model are
heavy).
"""
