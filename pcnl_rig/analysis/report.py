"""A self-contained HTML report of a comparison (and optionally a fit): plots embedded as base64 PNG, tables, run
metadata.  It opens from disk in any browser, no server.  The PNGs are also written beside it.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pcnl_rig.analysis.compare import TrialComparison, series_summary
from pcnl_rig.analysis.fitting import OkamuraFit
from pcnl_rig.analysis.plots import save_png, series_figure, trial_figure
from pcnl_rig.analysis.reference import table_columns, table_rows
from pcnl_rig.errors import RigError

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: .8em 0; font-size: .85em; }
/* Wide tables fit the page: fixed layout over the page width, long names and headers wrap. */
table.wide { table-layout: fixed; width: 100%; }
th, td { border: 1px solid #ccc; padding: .25em .4em; text-align: right; overflow-wrap: anywhere; }
th { background: #f2f2f2; } td.l, th.l { text-align: left; }
img { max-width: 100%; border: 1px solid #ddd; margin: .5em 0; }
.note { color: #555; font-size: .9em; } details { margin: .5em 0; }
"""


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "–"
        return f"{v:.{digits}g}"
    return html.escape(str(v))


def _table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str]], cls: str = "") -> str:
    if len(columns) > 7:
        cls = f"{cls} wide".strip()
    head = "".join(f'<th class="l">{html.escape(title)}</th>' if i == 0 else f"<th>{html.escape(title)}</th>"
                   for i, (_, title) in enumerate(columns))
    body = []
    for r in rows:
        cells = "".join(f'<td class="l">{_fmt(r.get(k))}</td>' if i == 0 else f"<td>{_fmt(r.get(k))}</td>"
                        for i, (k, _) in enumerate(columns))
        body.append(f"<tr>{cells}</tr>")
    return f'<table class="{cls}"><tr>{head}</tr>{"".join(body)}</table>'


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "trial"


#: The per-trial table: at most 15 columns, so that each gets ≥ 80 px of a 1200 px page.  Peak depths are left to
#: the trial sections and the JSON (compared only where both peaks are the same feature).
SUMMARY_COLUMNS = (
    ("trial", "trial"), ("speed_mm_s", "speed mm/s"), ("max_depth_mm", "depth mm"),
    ("measured_peak_force_n", "peak N meas"), ("predicted_peak_force_n", "peak N pred"),
    ("diff_peak_force_n", "Δ peak N"), ("measured_n_punctures", "punctures meas"),
    ("measured_puncture_depths", "puncture depths mm"),
    ("measured_first_puncture_force_n", "1st puncture N meas"),
    ("predicted_first_puncture_force_n", "1st puncture N pred"),
    ("measured_steady_slope_n_per_mm", "slope N/mm meas"), ("predicted_steady_slope_n_per_mm", "slope N/mm pred"),
    ("rmse_insertion_n", "RMSE ins N"), ("rmse_n", "RMSE N"), ("correlation", "r"),
)

FIT_COLUMNS = (("name", "parameter"), ("value", "estimate"), ("ci_low", "95 % CI low"), ("ci_high", "95 % CI high"),
               ("stderr", "std. error"), ("unit", "unit"), ("fitted", "fitted"), ("ci", "interval from"))


def _metadata_html(c: TrialComparison) -> str:
    if not c.metadata:
        return ""
    rows = [{"key": k, "value": v if not isinstance(v, dict | list) else json.dumps(v)}
            for k, v in sorted(c.metadata.items())]
    return f"<details><summary>run metadata</summary>{_table(rows, (('key', 'field'), ('value', 'value')))}</details>"


def _punctures_html(c: TrialComparison) -> str:
    if not c.punctures:
        return ('<p class="note">No puncture found in the measured insertion (no drop larger than the noise band, '
                f"{c.seg.noise_n:.3g} N σ before motion, nor a knee).</p>")
    rows = [{"n": i + 1, "depth": p.depth_mm - c.seg.contact_depth_mm, "force": p.force_n, "drop": p.drop_n,
             "t": p.t_s} for i, p in enumerate(c.punctures)]
    return _table(rows, (("n", "#"), ("depth", "depth below contact mm"), ("force", "peak N"), ("drop", "drop N"),
                         ("t", "t s")))


def write_report(comparisons: Sequence[TrialComparison], out_dir: str | Path, *, title: str = "Measured vs model",
                 fit: OkamuraFit | None = None, holdout: Sequence[TrialComparison] | None = None,
                 notes: Sequence[str] = (), versus_line: dict[str, Any] | None = None,
                 coverage: dict[str, Any] | None = None) -> Path:
    """Write ``report.html`` (self-contained) and its PNGs into ``out_dir``; return the HTML path.

    :param fit: a fit to show (estimates with confidence intervals) above the comparisons.
    :param holdout: comparisons of runs *not* used in the fit, shown as their own table.
    :param versus_line: the prediction's errors beside the straight-line reference's (reference.versus_line).
    :param coverage: how often the interval for an unseen insertion covered the held-out peaks.
    :raises RigError: when the directory cannot be written.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RigError(f"cannot create the report directory {out}: {err.strerror}") from err
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"]
    for n in notes:
        parts.append(f'<p class="note">{html.escape(n)}</p>')
    if fit is not None:
        parts.append(f"<h2>Fitted parameters ({len(fit.runs)} run(s))</h2>")
        parts.append(_table(fit.table(), FIT_COLUMNS, "fit"))
        rms = ", ".join(f"{k} {v:.3g} N" for k, v in fit.residual_rms_n.items())
        parts.append(f'<p class="note">Residual RMS per phase: {html.escape(rms)}. Runs: '
                     f'{html.escape(", ".join(fit.runs))}.</p>')
        for n in fit.notes:
            parts.append(f'<p class="note">{html.escape(n)}</p>')
    if holdout:
        parts.append(f"<h2>Held-out runs ({len(holdout)}): prediction of runs not used in the fit</h2>")
        parts.append(_table([h.summary() for h in holdout], SUMMARY_COLUMNS, "holdout"))
        parts.append(_summary_stats(holdout))
    if versus_line:
        parts.append("<h2>Against a straight line F = a + b·depth fitted on the same runs</h2>")
        parts.append(_table(table_rows(versus_line), table_columns(), "versus-line"))
        parts.append('<p class="note">ratio = model / line; below 1 the model predicts better.</p>')
    if coverage:
        parts.append(f'<p class="note">{100 * coverage["level"]:.0f} % interval for an unseen insertion (from the '
                     f'spread of the {coverage["fitted_runs"]} fitted runs, drawn as a band): it covers '
                     f'{coverage["covered"]} of {coverage["held_out"]} held-out peaks.</p>')
    all_trials = list(comparisons) + [h for h in (holdout or []) if h not in comparisons]
    if not all_trials:
        raise RigError("nothing to report: no comparisons given")
    if comparisons:
        parts.append(f"<h2>Summary ({len(comparisons)} trial(s))</h2>")
        parts.append(_table([c.summary() for c in comparisons], SUMMARY_COLUMNS, "summary"))
        parts.append(_summary_stats(comparisons))
    else:
        parts.append("<h2>Per-trial summary</h2>")
    series_png = save_png(series_figure(all_trials), out / "series.png")
    parts.append(_img(series_png, "per-trial summary: peak force against speed and depth, RMSE per trial"))
    for c in all_trials:
        slug = _slug(c.name)
        png = save_png(trial_figure(c), out / f"{slug}.png")
        parts.append(f'<h2 id="{html.escape(slug)}">{html.escape(c.name)}</h2>')
        parts.append(f'<p class="note">prediction: {html.escape(c.predictor)}; speed {c.speed_mm_s:.3g} mm/s; '
                     f"contact at {c.seg.contact_depth_mm:.3g} mm; baseline noise {c.seg.noise_n:.3g} N</p>")
        parts.append(_img(png, f"{c.name}: force versus depth with the model overlaid; force versus time; residuals"))
        parts.append(_punctures_html(c))
        parts.append(_metadata_html(c))
    parts.append("</body></html>")
    path = out / "report.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path


def _summary_stats(trials: Sequence[TrialComparison]) -> str:
    s = series_summary(trials)
    rows = []
    for key, label in (("rmse_n", "RMSE N"), ("correlation", "correlation r"),
                       ("diff_peak_force_n", "Δ peak force N (pred − meas)"),
                       ("abs_diff_peak_force_n", "|Δ peak force| N"),
                       ("diff_steady_slope_n_per_mm", "Δ steady slope N/mm")):
        rows.append({"what": label, **s[key]})
    return _table(rows, (("what", "over trials"), ("mean", "mean"), ("sd", "SD"), ("min", "min"), ("max", "max")),
                  "stats")
