"""The thesis' results next to the model's: first contact (Table 4.1), deflection, reaching the moving target."""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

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


def _deflection_rows(params: ModelParams) -> list[ReproRow]:
    rows: list[ReproRow] = []
    for length_cm, th_y, th_z, lo, hi in ((5, 1.7, 1.4, 1.2, 2.2), (10, 4.75, 4.0, 3.5, 6.0)):
        p = _with(_with(params, "deflection", natural_length_m=length_cm / 100.0), "grid", enabled=False)
        out = deflection(p)
        y, z = float(out["tip_deflection_y_mm"][0]), float(out["tip_deflection_z_mm"][0])
        cond = f"natural length {length_cm} cm, no grid"
        rows += [
            ReproRow("deflection", "tip deflection y", cond, "mm", th_y, y, f"{lo}–{hi} mm", lo <= y <= hi),
            ReproRow("deflection", "tip deflection z", cond, "mm", th_z, z, "(reported)", True),
        ]
    return rows


def _reach_rows(params: ModelParams) -> list[ReproRow]:
    # The thesis' reaching run: natural length 5 cm, deflection along y only, no grid.
    p = _with(_with(_with(params, "deflection", natural_length_m=0.05, force_angle_deg=90.0), "grid", enabled=False),
              "controller")
    out = reach_target(p)
    t_arr, miss = float(out["arrival_time_s"][0]), float(out["miss_distance_mm"][0])
    arrived = bool(out["arrived"][0])
    cond = "natural length 5 cm, deflection along y, no grid"
    return [
        ReproRow("reach target", "arrival time", cond, "s", 7.45, t_arr, "5–10 s", arrived and 5.0 <= t_arr <= 10.0),
        ReproRow("reach target", "miss distance", cond, "mm", 2.46, miss, "< 5 mm", arrived and miss < 5.0),
    ]


def reproduce(params: ModelParams | None = None) -> list[ReproRow]:
    """Run the thesis' scenarios with ``params`` (default: the ``thesis`` preset) and compare, row by row."""
    p = params if params is not None else preset("thesis")
    return _first_contact_rows(p) + _deflection_rows(p) + _reach_rows(p)


def rows_ok(rows: list[ReproRow]) -> bool:
    """Whether every row meets its criterion."""
    return all(r.ok for r in rows) and not any(np.isnan(r.model) for r in rows)
