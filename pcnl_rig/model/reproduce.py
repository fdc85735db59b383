"""The thesis' results next to the model's: first contact (Table 4.1), deflection and reaching the moving target
(each without and with the template grid), and the trends of the thesis' deflection study.

A row whose thesis value is NaN has no number in the thesis (the grid runs, the speed bound): its criterion is a
physical check instead.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from pcnl_rig.model.batch import batch_from_overrides
from pcnl_rig.model.params import ModelParams
from pcnl_rig.model.presets import preset
from pcnl_rig.model.scenarios import deflection, first_contact, reach_target

#: Thesis Table 4.1 (subset): velocity mm/s → (normal N, friction mN, damping mN, surface displacement mm, ms).
THESIS_FIRST_CONTACT: dict[float, tuple[float, float, float, float, float]] = {
    5.8: (1.4, 10.0, 50.0, 0.3, 120.0),
    9.3: (1.4, 10.0, 100.0, 0.1, 100.0),
    22.5: (1.53, 7.0, 200.0, 0.19, 26.0),
    60.0: (2.3, 4.0, 535.0, 0.09, 11.0),
    160.0: (2.8, 0.1, 1600.0, 0.025, 5.3),
}


@dataclass(frozen=True)
class ReproRow:
    """One compared quantity; ``ok`` says whether the model meets ``criterion``."""

    scenario: str
    quantity: str
    condition: str
    unit: str
    thesis: float
    model: float
    criterion: str
    ok: bool

    @property
    def ratio(self) -> float:
        return self.model / self.thesis if self.thesis else math.nan

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ratio"] = self.ratio
        return d


def _rising(values: list[float]) -> bool:
    return all(b > a for a, b in itertools.pairwise(values))


def _falling(values: list[float]) -> bool:
    return all(b < a for a, b in itertools.pairwise(values))


def _first_contact_rows(params: ModelParams) -> list[ReproRow]:
    speeds = list(THESIS_FIRST_CONTACT)
    res = [first_contact(params, v) for v in speeds]
    normal = [float(r["normal_force_n"][0]) for r in res]
    friction = [float(r["friction_force_n"][0]) * 1e3 for r in res]
    damping = [float(r["damping_force_n"][0]) * 1e3 for r in res]
    surface = [float(r["surface_displacement_mm"][0]) for r in res]
    duration = [float(r["duration_ms"][0]) for r in res]
    rows: list[ReproRow] = []
    for i, v in enumerate(speeds):
        th = THESIS_FIRST_CONTACT[v]
        cond = f"{v:g} mm/s"
        rows += [
            ReproRow("first contact", "normal force", cond, "N", th[0], normal[i], "±25 %, rising with velocity",
                     abs(normal[i] / th[0] - 1) <= 0.25 and _rising(normal)),
            ReproRow("first contact", "friction force", cond, "mN", th[1], friction[i], "falling with velocity",
                     _falling(friction)),
            ReproRow("first contact", "damping force", cond, "mN", th[2], damping[i], "±30 %, rising with velocity",
                     abs(damping[i] / th[2] - 1) <= 0.30 and _rising(damping)),
            ReproRow("first contact", "surface displacement", cond, "mm", th[3], surface[i],
                     "≤ 0.1 mm" if v >= 60 else "< 1 mm", surface[i] <= 0.1 if v >= 60 else surface[i] < 1.0),
            ReproRow("first contact", "interaction duration", cond, "ms", th[4], duration[i],
                     "within ×2, falling with velocity", 0.5 <= duration[i] / th[4] <= 2.0 and _falling(duration)),
        ]
    return rows


def _with(params: ModelParams, section: str, **update: Any) -> ModelParams:
    return params.model_copy(update={section: getattr(params, section).model_copy(update=update)})


#: The thesis' grid runs: a 0.6 mm tip sphere; the tube radius here is the preset's (the study sweeps 0.5–1.7 mm).
GRID_TIP_RADIUS_M = 0.6e-3

#: The thesis' deflection results without grid: natural length cm → (y mm, z mm, spring force N, what the force is).
THESIS_DEFLECTION: dict[int, tuple[float, float, float, str]] = {
    5: (1.7, 1.4, 0.425, "at arrival (~5.5 s)"),
    10: (4.75, 4.0, 0.08, "peak, early"),
}


def _grid(params: ModelParams, on: bool) -> ModelParams:
    p = _with(params, "grid", enabled=on)
    return _with(p, "needle", tip_radius_m=GRID_TIP_RADIUS_M) if on else p


def _deflection_rows(params: ModelParams) -> list[ReproRow]:
    rows: list[ReproRow] = []
    for length_cm, (th_y, th_z, th_f, f_when) in THESIS_DEFLECTION.items():
        base = _with(params, "deflection", natural_length_m=length_cm / 100.0)
        free = deflection(_grid(base, False))
        held = deflection(_grid(base, True))
        y, z = float(free["tip_deflection_y_mm"][0]), float(free["tip_deflection_z_mm"][0])
        force = float(free["peak_spring_force_n"][0])
        cond = f"natural length {length_cm} cm, no grid"
        rows += [
            ReproRow("deflection", "tip deflection y", cond, "mm", th_y, y, "±25 %", abs(y / th_y - 1) <= 0.25),
            ReproRow("deflection", "tip deflection z", cond, "mm", th_z, z, "±25 %", abs(z / th_z - 1) <= 0.25),
            ReproRow("deflection", f"spring force ({f_when}; model: peak)", cond, "N", th_f, force,
                     "in the thesis' range 0.012–0.425 N", 0.012 <= force <= 0.425),
        ]
        cond = f"natural length {length_cm} cm, grid (tube {params.grid.radius_m * 1e3:g} mm, tip sphere 0.6 mm)"
        for axis in ("y", "z"):
            g_val, f_val = float(held[f"tip_deflection_{axis}_mm"][0]), float(free[f"tip_deflection_{axis}_mm"][0])
            rows.append(ReproRow("deflection", f"tip deflection {axis}", cond, "mm", math.nan, g_val,
                                 f"below no grid ({f_val:.3g} mm), above 0", 0.0 < g_val < f_val))
    return rows


#: The thesis' deflection runs end "when the tip reaches the target": natural length cm → arrival s (at the
#: preset's force angle, which the runs' y/z ratios point to).
THESIS_DEFLECTION_ARRIVAL: dict[int, float] = {5: 5.5, 10: 5.75}


def _deflection_run_arrival_rows(params: ModelParams) -> list[ReproRow]:
    rows: list[ReproRow] = []
    for length_cm, th_t in THESIS_DEFLECTION_ARRIVAL.items():
        out = reach_target(_grid(_with(params, "deflection", natural_length_m=length_cm / 100.0), False))
        t_arr = float(out["arrival_time_s"][0])
        cond = f"natural length {length_cm} cm, force angle {params.deflection.force_angle_deg:g}°, no grid"
        rows.append(ReproRow("reach target", "arrival time (the deflection run)", cond, "s", th_t, t_arr,
                             f"±15 % of {th_t:g} s", bool(out["arrived"][0]) and abs(t_arr / th_t - 1.0) <= 0.15))
    return rows


def _reach_rows(params: ModelParams) -> list[ReproRow]:
    # The thesis' reaching run: natural length 5 cm, deflection along y only; here also with the grid.
    base = _with(params, "deflection", natural_length_m=0.05, force_angle_deg=90.0)
    rows: list[ReproRow] = _deflection_run_arrival_rows(params)
    for on in (False, True):
        out = reach_target(_grid(base, on))
        t_arr, miss = float(out["arrival_time_s"][0]), float(out["miss_distance_mm"][0])
        arrived = bool(out["arrived"][0])
        in_tissue_v = float(out["peak_tissue_speed_mm_s"][0])
        bound = params.controller.max_speed_m_s * 1e3
        cond = "natural length 5 cm, deflection along y, " + ("grid (tip sphere 0.6 mm)" if on else "no grid")
        radius = params.target.radius_m * 1e3
        rows += [
            # ±15 % ([6.33, 8.57] s) cannot be met by any pace: the target passes near the axis only around 6 s
            # and 9 s (tests/model/test_model_steering.py; docs/model.md "Reaching the moving target").
            ReproRow("reach target", "arrival time", cond, "s", math.nan if on else 7.45, t_arr,
                     "±25 % of 7.45 s (no target pass in 6.4–8.6 s)", arrived and abs(t_arr / 7.45 - 1.0) <= 0.25),
            ReproRow("reach target", "miss distance", cond, "mm", math.nan if on else 2.46, miss,
                     f"inside the target (< {radius:g} mm)", arrived and miss < radius),
            ReproRow("reach target", "fastest advance in tissue", cond, "mm/s", math.nan, in_tissue_v,
                     f"below the {bound:g} mm/s speed bound (it never sets the result)",
                     in_tissue_v < bound),
        ]
        if on:
            rows.append(ReproRow("reach target", "grid contact time", cond, "s", math.nan,
                                 float(out["grid_contact_s"][0]), "> 0 (the grid acts)",
                                 float(out["grid_contact_s"][0]) > 0.0))
    return rows


#: The thesis' deflection study (chapter 5): sign of each trend (output, parameter) → +1 / −1.
THESIS_TRENDS: dict[tuple[str, str], int] = {
    ("arrival_time_s", "natural_length"): 1,
    ("arrival_time_s", "force_angle"): -1,
    ("miss_distance_mm", "natural_length"): 1,
    ("miss_distance_mm", "force_angle"): 1,
}


def trend_design() -> tuple[np.ndarray, np.ndarray]:
    """A 7 × 6 full factorial over the study's ranges: force angle 0–90°, natural length 0–11 cm."""
    angle, length = np.meshgrid(np.linspace(0.0, 90.0, 7), np.linspace(0.0, 0.11, 6))
    return angle.ravel(), length.ravel()


def _trend_rows(params: ModelParams) -> list[ReproRow]:
    from scipy.stats import spearmanr

    angle, length = trend_design()
    out = reach_target(batch_from_overrides(params, {"deflection.force_angle_deg": angle,
                                                     "deflection.natural_length_m": length}))
    ok = np.asarray(out["arrived"], dtype=bool)
    cond = f"7 × 6 grid, angle 0–90°, natural length 0–11 cm; {int(ok.sum())}/{ok.size} arrived"
    rows = []
    for (output, name), sign in THESIS_TRENDS.items():
        x = angle if name == "force_angle" else length
        rho = float(spearmanr(x[ok], out[output][ok])[0])
        word = "shortens" if sign < 0 else "lengthens" if output == "arrival_time_s" else "increases"
        rows.append(ReproRow("deflection study", f"{output} vs {name} (Spearman)", cond, "", float(sign), rho,
                             f"sign {'+' if sign > 0 else '−'} (thesis: larger {name} {word} it)",
                             bool(np.sign(rho) == sign)))
    return rows


def reproduce(params: ModelParams | None = None) -> list[ReproRow]:
    """Run the thesis' scenarios with ``params`` (default: the ``thesis`` preset) and compare, row by row."""
    p = params if params is not None else preset("thesis")
    return _first_contact_rows(p) + _deflection_rows(p) + _reach_rows(p) + _trend_rows(p)


def rows_ok(rows: list[ReproRow]) -> bool:
    """Whether every row meets its criterion."""
    return all(r.ok for r in rows) and not any(np.isnan(r.model) for r in rows)


def _fmt(value: float) -> str:
    return "—" if not math.isfinite(value) else f"{value:.4g}"


def rows_markdown(rows: list[ReproRow]) -> str:
    """The rows as a Markdown table (``pcnl-rig model reproduce --markdown``, pasted into docs/model.md)."""
    lines = ["| scenario | quantity | condition | unit | thesis | model | ratio | criterion | ok |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.scenario} | {r.quantity} | {r.condition} | {r.unit} | {_fmt(r.thesis)} | {_fmt(r.model)} "
                     f"| {_fmt(r.ratio)} | {r.criterion} | {'yes' if r.ok else '**NO**'} |")
    return "\n".join(lines) + "\n"
