"""The series report: the analysis package's measured-versus-model report over the trials of a series.

One report implementation serves the demo, ``pcnl-rig compare`` and ``pcnl-rig fit``
(:func:`pcnl_rig.analysis.report.write_report`): per trial a PNG of force against depth with the model driven along
the measured trajectory, the residuals, the punctures and the run metadata, and a self-contained HTML page.
"""

from __future__ import annotations

from pathlib import Path

from pcnl_rig.analysis.compare import TrialComparison, compare_run
from pcnl_rig.analysis.phases import SegmentOptions
from pcnl_rig.analysis.predict import ModelPredictor
from pcnl_rig.analysis.report import write_report
from pcnl_rig.errors import RigError
from pcnl_rig.experiment.runner import SeriesResult
from pcnl_rig.model.params import ModelParams
from pcnl_rig.recording.loader import load_run


def write_series_report(result: SeriesResult, params: ModelParams, out_dir: Path) -> Path:
    """Compare every trial that recorded an insertion with the model; write ``report.html`` and one PNG per trial.

    Trials that stopped before inserting (a trip on approach, say) are listed in the report's notes, not dropped.
    :returns: the HTML page's path.
    """
    # The rig's depth is registered to the gel surface, so the model is not shifted to the detected contact.
    predictor = ModelPredictor(params, align_contact=False)
    # Contact is where the tip reaches the surface; the FT300's 100 Hz samples are smoothed over 50 ms (1 mm at
    # 20 mm/s) so that a puncture stands out of the sensor's noise.
    comparisons: list[TrialComparison] = []
    notes = [f"series {result.out_dir.name}: {result.status}" + (f" — {result.reason}" if result.reason else "")]
    for r in result.trials:
        t = r.trial
        label = f"trial {t.index} ({t.speed_mm_s:g} mm/s to {t.depth_mm:g} mm at {t.site.name}): {r.status}"
        if r.reason:
            label += f" — {r.reason}"
        options = SegmentOptions(surface_depth_mm=0.0, smooth_s=0.05, speed_mm_s=t.speed_mm_s)
        try:
            comparison = compare_run(load_run(r.path), predictor, options)
        except RigError as err:
            notes.append(f"{label}; not compared: {err}")
            continue
        notes.append(label)
        comparisons.append(comparison)
    if not comparisons:
        raise RigError(f"no trial of {result.out_dir} recorded an insertion to report on")
    return write_report(comparisons, out_dir, title=f"{result.out_dir.name}: measured vs model", notes=notes)
