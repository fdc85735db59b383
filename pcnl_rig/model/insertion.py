"""Whole constant-velocity insertions, as the rig runs them: stand-off → accelerate → constant speed → stop at depth
→ dwell → (retract).  Batched over parameter sets; a batch of one takes the scalar fast path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from pcnl_rig.errors import ConfigError
from pcnl_rig.model.axial import AxialBatch, AxialScalar
from pcnl_rig.model.batch import ParamBatch, as_batch
from pcnl_rig.model.params import ModelParams


@dataclass(frozen=True)
class MotionProfile:
    """A prescribed tip trajectory: t (T,) s, strictly increasing (steps may vary), depth (T,) m, velocity (T,) m/s."""

    t_s: np.ndarray
    depth_m: np.ndarray
    velocity_m_s: np.ndarray

    @property
    def dt_s(self) -> float:
        return float(self.t_s[1] - self.t_s[0]) if self.t_s.size > 1 else 0.0


def _trapezoid(t: np.ndarray, distance: float, vmax: float, accel: float) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity of a rest-to-rest move of ``distance`` (≥ 0) at times ``t`` from its start."""
    if distance <= 0.0:
        return np.zeros_like(t), np.zeros_like(t)
    ta = vmax / accel
    if accel * ta * ta > distance:  # triangular: never reaches vmax
        ta = math.sqrt(distance / accel)
        vmax = accel * ta
    tc = (distance - accel * ta * ta) / vmax
    total = 2 * ta + tc
    tt = np.clip(t, 0.0, total)
    pos = np.where(tt < ta, 0.5 * accel * tt**2,
                   np.where(tt < ta + tc, 0.5 * accel * ta**2 + vmax * (tt - ta),
                            distance - 0.5 * accel * (total - tt) ** 2))
    vel = np.where(tt < ta, accel * tt, np.where(tt < ta + tc, vmax, accel * (total - tt)))
    vel = np.where(t >= total, 0.0, vel)
    return pos, vel


def _move_duration(distance: float, vmax: float, accel: float) -> float:
    if distance <= 0.0:
        return 0.0
    ta = vmax / accel
    if accel * ta * ta > distance:
        return 2.0 * math.sqrt(distance / accel)
    return 2 * ta + (distance - accel * ta * ta) / vmax


def insertion_profile(speed_mm_s: float, depth_mm: float, *, accel_mm_s2: float = 1000.0, dwell_s: float = 0.0,
                      retract: bool = False, standoff_mm: float = 5.0, dt_s: float = 1e-3) -> MotionProfile:
    """The rig's insertion trajectory of the tip, from ``-standoff_mm`` to ``depth_mm`` (and back if ``retract``).

    :raises ConfigError: for a non-positive speed, acceleration or step, or a negative dwell.
    """
    if speed_mm_s <= 0 or accel_mm_s2 <= 0 or dt_s <= 0 or dwell_s < 0 or standoff_mm < 0:
        raise ConfigError(f"insertion needs speed > 0 (got {speed_mm_s}), acceleration > 0 ({accel_mm_s2}), "
                          f"dt > 0 ({dt_s}), dwell ≥ 0 ({dwell_s}) and stand-off ≥ 0 ({standoff_mm})")
    v, a = speed_mm_s * 1e-3, accel_mm_s2 * 1e-3
    start = -standoff_mm * 1e-3
    dist = depth_mm * 1e-3 - start
    if dist <= 0:
        raise ConfigError(f"depth {depth_mm} mm must lie below the stand-off (-{standoff_mm} mm)")
    t_in = _move_duration(dist, v, a)
    total = t_in + dwell_s + (t_in if retract else 0.0)
    n = math.ceil(total / dt_s - 1e-9) + 1
    t = np.arange(n) * dt_s
    pos, vel = _trapezoid(t, dist, v, a)
    if retract:
        back, vback = _trapezoid(t - (t_in + dwell_s), dist, v, a)
        after = t >= t_in + dwell_s
        pos = np.where(after, dist - back, pos)
        vel = np.where(after, -vback, vel)
    return MotionProfile(t_s=t, depth_m=start + pos, velocity_m_s=vel)


@dataclass(frozen=True)
class InsertionResult:
    """One simulated insertion per parameter set: time series with a leading batch axis (B, T).

    Force sign: positive = the tissue resists insertion (pushes the needle back toward its base).
    ``base_depth_mm`` is where the needle base is along the insertion axis (tip depth minus needle length: the needle
    is axially rigid).  Puncture arrays are (B, n_layers), NaN where a layer was not punctured.
    """

    t_s: np.ndarray
    velocity_mm_s: np.ndarray
    tip_depth_mm: np.ndarray
    base_depth_mm: np.ndarray
    axial_force_n: np.ndarray
    normal_force_n: np.ndarray
    contact_friction_n: np.ndarray
    contact_damping_n: np.ndarray
    cutting_force_n: np.ndarray
    shaft_friction_n: np.ndarray
    surface_displacement_mm: np.ndarray
    n_punctured: np.ndarray
    punctured: np.ndarray
    puncture_depth_mm: np.ndarray
    puncture_time_s: np.ndarray
    puncture_force_n: np.ndarray

    @property
    def size(self) -> int:
        return int(self.axial_force_n.shape[0])

    def to_frame(self, i: int = 0) -> pd.DataFrame:
        """The i-th run as a DataFrame, one row per step."""
        return pd.DataFrame({
            "t_s": self.t_s,
            "velocity_mm_s": self.velocity_mm_s,
            "tip_depth_mm": self.tip_depth_mm[i],
            "base_depth_mm": self.base_depth_mm[i],
            "axial_force_n": self.axial_force_n[i],
            "normal_force_n": self.normal_force_n[i],
            "contact_friction_n": self.contact_friction_n[i],
            "contact_damping_n": self.contact_damping_n[i],
            "cutting_force_n": self.cutting_force_n[i],
            "shaft_friction_n": self.shaft_friction_n[i],
            "surface_displacement_mm": self.surface_displacement_mm[i],
            "n_punctured": self.n_punctured[i],
        })


#: Up to this batch size the float path runs once per set; above it the numpy batch path wins.
_SCALAR_MAX_BATCH = 16

_CHANNELS = ("axial_n", "normal_n", "contact_friction_n", "contact_damping_n", "cutting_n", "shaft_friction_n",
             "surface_displacement_m")


def run_profile(params: ModelParams | ParamBatch, profile: MotionProfile) -> InsertionResult:
    """Drive the axial interaction along a prescribed tip trajectory."""
    batch = as_batch(params)
    t, x, v = profile.t_s, profile.depth_m, profile.velocity_m_s
    if t.ndim != 1 or x.shape != t.shape or v.shape != t.shape or t.size < 2:
        raise ConfigError(f"a motion profile needs equal 1-D arrays of at least 2 samples (t {t.shape}, depth "
                          f"{x.shape}, velocity {v.shape})")
    steps = np.diff(t)
    if not np.all(steps > 0):
        raise ConfigError("a motion profile's times must increase strictly (found a step ≤ 0 at sample "
                          f"{int(np.argmax(steps <= 0)) + 1})")
    hs = steps.tolist()  # steps may vary (a measured trajectory); each is integrated exactly
    n_t, n_l, n_b = t.size, batch.n_layers, batch.size
    out = {c: np.zeros((n_b, n_t)) for c in _CHANNELS}
    n_punct = np.zeros((n_b, n_t), dtype=np.int8)
    p_depth: np.ndarray = np.full((n_b, n_l), np.nan)
    p_time: np.ndarray = np.full((n_b, n_l), np.nan)
    p_force: np.ndarray = np.full((n_b, n_l), np.nan)
    if n_b <= _SCALAR_MAX_BATCH:
        # Small batches: numpy's per-call cost on tiny arrays exceeds the arithmetic, so loop the float path.
        xs, vs = x.tolist(), v.tolist()
        punct_rows = []
        for i in range(n_b):
            sc = AxialScalar(batch.params(i))
            sc.set_position(xs[0])
            rows = [out[c][i] for c in _CHANNELS]
            count = n_punct[i]
            for j in range(1, n_t):
                h = hs[j - 1]
                f = sc.step(xs[j], vs[j], h)
                for row, val in zip(rows, (f.axial_n, f.normal_n, f.contact_friction_n, f.contact_damping_n,
                                           f.cutting_n, f.shaft_friction_n, f.surface_displacement_m), strict=True):
                    row[j] = val
                if sc.events:
                    for layer, frac, depth, force in sc.events:
                        p_depth[i, layer], p_time[i, layer], p_force[i, layer] = depth, t[j - 1] + frac * h, force
                    sc.events.clear()
                count[j] = sum(sc.punctured)
            punct_rows.append(sc.punctured)
        punctured = np.asarray(punct_rows)
    else:
        ax = AxialBatch(batch)
        ax.set_position(x[0])
        for j in range(1, n_t):
            h = hs[j - 1]
            f = ax.step(np.full(n_b, x[j]), np.full(n_b, v[j]), h)
            for c, val in zip(_CHANNELS, (f.axial_n, f.normal_n, f.contact_friction_n, f.contact_damping_n,
                                          f.cutting_n, f.shaft_friction_n, f.surface_displacement_m), strict=True):
                out[c][:, j] = val
            new = np.isnan(p_time) & ax.punctured
            if new.any():
                p_time = np.where(new, t[j - 1] + ax.puncture_frac * h, p_time)
            n_punct[:, j] = ax.punctured.sum(axis=1)
        p_depth, p_force = ax.puncture_depth.copy(), ax.puncture_force.copy()
        punctured = ax.punctured.copy()
    tip_mm = np.broadcast_to(x * 1e3, (n_b, n_t))
    length_mm = batch.get("needle.length_m")[:, None] * 1e3
    return InsertionResult(
        t_s=t, velocity_mm_s=v * 1e3, tip_depth_mm=np.array(tip_mm), base_depth_mm=tip_mm - length_mm,
        axial_force_n=out["axial_n"], normal_force_n=out["normal_n"], contact_friction_n=out["contact_friction_n"],
        contact_damping_n=out["contact_damping_n"], cutting_force_n=out["cutting_n"],
        shaft_friction_n=out["shaft_friction_n"], surface_displacement_mm=out["surface_displacement_m"] * 1e3,
        n_punctured=n_punct, punctured=punctured, puncture_depth_mm=p_depth * 1e3, puncture_time_s=p_time,
        puncture_force_n=p_force,
    )


def simulate_insertion(params: ModelParams | ParamBatch, speed_mm_s: float, depth_mm: float, *,
                       accel_mm_s2: float = 1000.0, dwell_s: float = 0.0, retract: bool = False,
                       standoff_mm: float = 5.0, dt_s: float = 1e-3) -> InsertionResult:
    """Simulate the rig's constant-velocity insertion for one parameter set or a batch.

    The tip starts ``standoff_mm`` above the surface, accelerates at ``accel_mm_s2`` to ``speed_mm_s``, stops at
    ``depth_mm`` below the surface, dwells ``dwell_s`` and, if ``retract``, comes back to the stand-off.

    :raises ConfigError: for an impossible motion (non-positive speed, depth above the stand-off, …).
    """
    profile = insertion_profile(speed_mm_s, depth_mm, accel_mm_s2=accel_mm_s2, dwell_s=dwell_s, retract=retract,
                                standoff_mm=standoff_mm, dt_s=dt_s)
    return run_profile(params, profile)
