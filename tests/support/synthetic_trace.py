"""Synthetic insertions from the Okamura-type structure with known parameters (for tests and examples)."""

from __future__ import annotations

import numpy as np

from pcnl_rig.analysis.okamura import OkamuraParams, predict_force
from pcnl_rig.analysis.trace import NeedleTrace, velocity_from_depth


def trajectory(speed_mm_s: float, depth_mm: float, *, start_mm: float = -5.0, rest_s: float = 0.5,
               dwell_s: float = 1.0, retract: bool = True, fs_hz: float = 500.0) -> tuple[np.ndarray, np.ndarray]:
    """Time and depth of a constant-velocity stroke: rest, advance to ``depth_mm``, dwell, retract to the start."""
    dt = 1.0 / fs_hz
    travel = depth_mm - start_mm
    t_move = travel / speed_mm_s
    t_total = rest_s + t_move + dwell_s + (t_move + rest_s if retract else 0.0)
    t = np.arange(0.0, t_total, dt)
    d = np.full(t.size, start_mm)
    adv = (t >= rest_s) & (t < rest_s + t_move)
    d[adv] = start_mm + speed_mm_s * (t[adv] - rest_s)
    hold_end = rest_s + t_move + dwell_s
    d[(t >= rest_s + t_move) & (t < hold_end)] = depth_mm
    if retract:
        back = (t >= hold_end) & (t < hold_end + t_move)
        d[back] = depth_mm - speed_mm_s * (t[back] - hold_end)
        d[t >= hold_end + t_move] = start_mm
    else:
        d[t >= rest_s + t_move] = depth_mm
    return t, d


def synthetic_trace(params: OkamuraParams, speed_mm_s: float = 5.0, depth_mm: float = 40.0, *, contact_mm: float = 0.0,
                    noise_n: float = 0.02, fs_hz: float = 500.0, seed: int = 0, retract: bool = True,
                    name: str = "synthetic") -> NeedleTrace:
    """One insertion whose force is the structure plus seeded white noise (held constant while standing still)."""
    t, d = trajectory(speed_mm_s, depth_mm, retract=retract, fs_hz=fs_hz)
    v = velocity_from_depth(t, d)
    ideal = NeedleTrace(name, t, d, v, np.zeros_like(t))
    f = predict_force(params, ideal, contact_mm, speed_mm_s)
    # The structure is silent at standstill; hold the last predicted force, as a stationary needle in gel roughly does.
    idx = np.where(np.isfinite(f), np.arange(f.size), 0)
    np.maximum.accumulate(idx, out=idx)
    f = np.where(np.isfinite(f), f, f[idx])
    f = np.nan_to_num(f)
    rng = np.random.default_rng(seed)
    return NeedleTrace(name, t, d, v, f + rng.normal(0.0, noise_n, t.size))
