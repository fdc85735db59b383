"""Where a predicted force comes from: the model driven along the measured trajectory, a recorded live prediction,
or the fitted Okamura-type structure.  Each gives the force at every sample of a measured trace.

Driving the model with the *measured* tip trajectory (shifted so the detected contact is the model's surface) aligns
measured and predicted force on time and on depth at once, whatever the speed profile, dwell or retraction was.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pandas as pd

from pcnl_rig.analysis.okamura import OkamuraParams, predict_force
from pcnl_rig.analysis.phases import Phase, Segmentation
from pcnl_rig.analysis.trace import NeedleTrace, velocity_from_depth
from pcnl_rig.errors import RigError
from pcnl_rig.model.insertion import MotionProfile, run_profile
from pcnl_rig.model.params import ModelParams

#: The model is stepped on a uniform grid of at most this many steps (1 kHz data is thinned for speed).
MAX_MODEL_STEPS = 40_000
#: The finest step the model is run at along a measured trajectory (s).
MODEL_DT_S = 0.001
#: Depth reversals smaller than this (mm) are dither of a stopped arm, not motion.
DITHER_MM = 0.2
#: A turn where the depth stays within DITHER_MM this long (s) is a stop (a dwell), not a reversal in passing.
STOP_S = 0.1


def without_dither(depth_mm: np.ndarray, width_mm: float, t_s: np.ndarray | None = None) -> np.ndarray:
    """``depth_mm`` made monotone between its turning points, a turn counting only when the depth then travels
    ``width_mm`` back (a zigzag filter, applied to the whole record: a real reversal is kept from its very start).

    :param t_s: the sample times; with them, a turn where the depth stays within ``width_mm`` of the turning point
        for :data:`STOP_S` or longer is a stop, held at the turning point until the depth leaves that band.
    """
    d = np.asarray(depth_mm, dtype=float)
    if d.size < 2:
        return d.copy()
    turns = [0]
    ext, up = 0, bool(d[-1] >= d[0])
    for i in range(1, d.size):
        if (d[i] > d[ext]) == up and d[i] != d[ext]:
            ext = i  # the stroke goes on: a new extreme
        elif abs(d[i] - d[ext]) > width_mm:
            turns.append(ext)  # came back far enough: the extreme was a turning point
            ext, up = i, not up
    turns.append(d.size - 1)
    out = d.copy()
    for a_, b_ in itertools.pairwise(turns):
        seg = d[a_:b_ + 1]
        rising = seg[-1] >= seg[0]
        # A stop at the turn (an overshoot that settles back, then jitter through a dwell): until the depth leaves
        # the band around the turning point for good, the arm stands still.  Made monotone from the turn instead,
        # each new low of the jitter would be a retraction step, and one such step flips the model's friction to
        # the retraction side for the whole dwell (−0.6 N predicted against +0.6 N measured).
        near = np.flatnonzero(np.abs(seg - seg[0]) <= width_mm)
        hold = min(int(near[-1]), seg.size - 2) if near.size else 0
        if t_s is None or t_s[a_ + hold] - t_s[a_] < STOP_S:
            hold = 0  # the direction simply reversed (no stop): keep the reversal from its very start
        # The motion out of the stop began where the depth last stopped moving steadily one way before leaving the
        # band (jitter goes both ways, a start does not): the hold ends there, not 0.2 mm late.
        while hold > 0 and ((seg[hold] <= seg[hold + 1]) if rising else (seg[hold] >= seg[hold + 1])):
            hold -= 1
        seg = np.concatenate([np.full(hold + 1, seg[0]), np.clip(seg[hold + 1:], *sorted((seg[0], seg[-1])))])
        out[a_:b_ + 1] = np.maximum.accumulate(seg) if rising else np.minimum.accumulate(seg)
    return out


def _held_through(depth_mm: np.ndarray, still: np.ndarray) -> np.ndarray:
    """``depth_mm`` held, through each run of ``still`` samples, where the motion before it ended (the sample before
    the run): a stop that settles back by a few µm (40.025 → 40.000 mm) is no retraction step."""
    out = depth_mm.copy()
    idx = np.flatnonzero(still)
    if idx.size:
        for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
            out[run] = depth_mm[max(int(run[0]) - 1, 0)]
    return out


class Predictor(Protocol):
    """Predicted axial force (N) at every sample of ``trace``; NaN where the predictor says nothing."""

    @property
    def label(self) -> str: ...

    def __call__(self, trace: NeedleTrace, seg: Segmentation) -> np.ndarray: ...


@dataclass(frozen=True)
class ModelPredictor:
    """The lumped-parameter model, driven along the measured trajectory.

    :param align_contact: shift depth so the detected contact is the model's surface (depth 0).  Right for imported
        data, whose displacement has an arbitrary origin; for a rig run whose depth is registered to the surface the
        shift is only the detection lag (threshold / stiffness) and can be turned off.
    """

    params: ModelParams
    align_contact: bool = True
    label: str = "model"

    def __call__(self, trace: NeedleTrace, seg: Segmentation) -> np.ndarray:
        offset = seg.contact_depth_mm if self.align_contact else 0.0
        t0, t1 = float(trace.t_s[0]), float(trace.t_s[-1])
        # The model's own step (≤ 1 ms: its contact and Karnopp friction are stiff), coarsened only for long records.
        dt = max(min(float(np.median(np.diff(trace.t_s))), MODEL_DT_S), (t1 - t0) / MAX_MODEL_STEPS)
        grid = np.arange(t0, t1 + 0.5 * dt, dt)
        # A recorded stop is not clean: the depth of a stopping arm overshoots and dithers by tens of µm (state
        # jitter, the extrapolation between robot states), and a reversal faster than the stick band flips the
        # model's friction to the retraction side and holds it there through the dwell (−2.2 N predicted against
        # +2.3 N measured on the simulated rig).  The model is driven along the depth with reversals smaller than
        # DITHER_MM taken out.
        drive = without_dither(trace.depth_mm, DITHER_MM, trace.t_s)
        # Through a dwell the arm is commanded still: whatever the record still shows (a late state, the carried
        # depth settling) is no motion, and must not turn the model's friction to the retraction side.
        drive = _held_through(drive, seg.mask(Phase.DWELL))
        depth = np.interp(grid, trace.t_s, drive) - offset
        # The velocity is a difference over 50 ms: a sample-to-sample derivative of quantised or jittery
        # displacement would flip the model's Karnopp friction in and out of its stick band near standstill.
        vel = np.interp(grid, trace.t_s, velocity_from_depth(trace.t_s, drive))
        profile = MotionProfile(t_s=grid - t0, depth_m=depth * 1e-3, velocity_m_s=vel * 1e-3)
        res = run_profile(self.params, profile)
        return np.interp(trace.t_s, grid, res.axial_force_n[0])


@dataclass(frozen=True)
class OkamuraPredictor:
    """The fitted Okamura-type structure (no prediction while standing still in tissue)."""

    params: OkamuraParams
    label: str = "fitted structure"

    def __call__(self, trace: NeedleTrace, seg: Segmentation) -> np.ndarray:
        return predict_force(self.params, trace, seg.contact_depth_mm, seg.speed_mm_s) + seg.baseline_n


@dataclass(frozen=True)
class RecordedPredictor:
    """The model prediction recorded live on ``/model/prediction``, aligned on time."""

    frame: pd.DataFrame
    label: str = "recorded prediction"

    def __call__(self, trace: NeedleTrace, seg: Segmentation) -> np.ndarray:
        if "axial_force_n" not in self.frame.columns or self.frame.empty:
            raise RigError("the /model/prediction topic has no axial_force_n samples")
        f = self.frame.sort_index()
        t = np.asarray(f.index, dtype=float)
        y = f["axial_force_n"].to_numpy(dtype=float)
        out = np.interp(trace.t_s, t, y)
        # No extrapolation beyond the recorded prediction.
        out[(trace.t_s < t[0]) | (trace.t_s > t[-1])] = np.nan
        return out
