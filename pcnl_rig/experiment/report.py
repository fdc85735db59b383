"""The series report: measured-versus-model axial force per trial (PNG), and an HTML page that shows them all."""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from pcnl_rig.experiment.predict import PredictedCurve
from pcnl_rig.experiment.runner import SeriesResult, TrialResult
from pcnl_rig.recording.loader import load_run


def _measured(result: TrialResult) -> tuple[np.ndarray, np.ndarray]:
    run = load_run(result.path, topics=["/needle"])
    df = run.topics.get("/needle")
    if df is None or df.empty:
        return np.array([]), np.array([])
    return df["depth_mm"].to_numpy(dtype=float), df["axial_force_n"].to_numpy(dtype=float)


def plot_trial(result: TrialResult, curve: PredictedCurve | None, path: Path) -> Path:
    """Axial force against tip depth, measured (from the trial's MCAP file) and predicted by the model."""
    import matplotlib

    matplotlib.use("Agg")  # headless: the demo runs in CI and over ssh
    import matplotlib.pyplot as plt

    depth, force = _measured(result)
    t = result.trial
    fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=110)
    try:
        if depth.size:
            ax.plot(depth, force, lw=0.9, color="tab:blue", label="measured (FT300, zeroed, −fz)")
        if curve is not None:
            ax.plot(curve.depth_mm, curve.axial_force_n, lw=1.4, color="tab:orange", label="model")
        ax.axvline(0.0, color="0.6", lw=0.8, ls=":")
        if not math.isnan(result.metrics.puncture_depth_mm):
            ax.axvline(result.metrics.puncture_depth_mm, color="tab:red", lw=0.8, ls="--", label="puncture")
        ax.set_xlabel("tip depth below the gel surface (mm)")
        ax.set_ylabel("axial force (N)")
        ax.set_title(f"trial {t.index}: {t.speed_mm_s:g} mm/s to {t.depth_mm:g} mm at {t.site.name} — "
                     f"{result.status}")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
        fig.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
    finally:
        plt.close(fig)
    return path


def write_series_report(result: SeriesResult, curves: dict[int, PredictedCurve], out_dir: Path) -> Path:
    """One PNG per trial plus ``report.html`` (summary table and the plots); returns the HTML page's path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows, images = [], []
    for r in result.trials:
        png = plot_trial(r, curves.get(r.trial.index), out_dir / f"{r.trial.slug}.png")
        images.append(png.name)
        m, t = r.metrics, r.trial
        cells = [t.index, t.site.name, f"{t.speed_mm_s:g}", f"{t.depth_mm:g}", r.status, f"{m.peak_force_n:.2f}",
                 "" if t.predicted_peak_n is None else f"{t.predicted_peak_n:.2f}", f"{m.puncture_depth_mm:.1f}",
                 f"{m.steady_mean_force_n:.2f}", r.reason]
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    head = "".join(f"<th>{h}</th>" for h in ("trial", "site", "mm/s", "depth mm", "status", "peak N",
                                             "model peak N", "puncture mm", "steady mean N", "reason"))
    body = "\n".join(f'<p><img src="{html.escape(i)}" alt="{html.escape(i)}"></p>' for i in images)
    page = (f"<!doctype html><meta charset='utf-8'><title>{html.escape(result.out_dir.name)}</title>"
            f"<h1>{html.escape(result.out_dir.name)}: {html.escape(result.status)}</h1>"
            f"<p>{html.escape(result.reason)}</p><table border=1 cellpadding=4><tr>{head}</tr>{''.join(rows)}"
            f"</table>{body}")
    index = out_dir / "report.html"
    index.write_text(page, encoding="utf-8")
    return index
