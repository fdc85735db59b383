"""What a rig recording says about its own insertion: the protocol's speed and depth, and when the insert phase ran.

A trial recorded by the runner has its protocol values in ``run_start`` (``speed_mm_s``, ``depth_mm``) and its
phases on ``/experiment/events``; its ``/needle`` depth is registered to the gel surface.  The comparison uses these
instead of guessing from the motion: the approach at 80 mm/s is faster than most insertions and dominates any speed
estimated from the velocity; the contact is where the commanded tip reaches the surface.  The punctures come from
the insert phase's samples through :func:`pcnl_rig.analysis.detection.insertion_events`, the same call the run
summary makes, so both report the same punctures (unless the user gives a puncture drop or window of their own).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from pcnl_rig.analysis.detection import InsertionEvents, PunctureEvent, insertion_events
from pcnl_rig.analysis.phases import SegmentOptions
from pcnl_rig.analysis.trace import NEEDLE_TOPIC, NeedleTrace, RunLike, trace_from_run

EVENTS_TOPIC = "/experiment/events"


@dataclass(frozen=True)
class RigInsertion:
    """The recorded protocol values of one rig trial and the time span of its insert phase (s since run start)."""

    speed_mm_s: float
    depth_mm: float
    t_start_s: float
    t_end_s: float


def _float(v: object) -> float:
    try:
        return float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def rig_insertion(run: RunLike) -> RigInsertion | None:
    """The insert phase of a rig trial, or None for anything else (an imported CSV, a series file)."""
    start = run.metadata.get("run_start") or {}
    speed, depth = _float(start.get("speed_mm_s")), _float(start.get("depth_mm"))
    events = run.topics.get(EVENTS_TOPIC)
    if not (math.isfinite(speed) and speed > 0 and math.isfinite(depth)) or events is None or events.empty:
        return None
    if "kind" not in events.columns or "name" not in events.columns:
        return None
    phases = events[events["kind"] == "phase"]
    t = np.asarray(phases.index, dtype=float)
    names = phases["name"].astype(str).to_numpy()
    hits = np.flatnonzero(names == "insert")
    if hits.size == 0:
        return None
    i = int(hits[0])
    t_end = float(t[i + 1]) if i + 1 < t.size else math.inf
    return RigInsertion(speed, depth, float(t[i]), t_end)


#: Fewer ``/needle`` samples than this in the insert phase: the events do not frame the samples (a recording made
#: by another writer); the trial is then segmented from its samples alone.
MIN_INSERT_SAMPLES = 10


@dataclass(frozen=True)
class InsertSamples:
    """The ``/needle`` samples of a rig trial's insert phase, as recorded: time (s), depth (mm), force (N)."""

    t_s: np.ndarray
    depth_mm: np.ndarray
    force_n: np.ndarray


def insert_samples(run: RunLike, ins: RigInsertion) -> InsertSamples | None:
    """The insert phase's finite samples, or None when the phase holds too few."""
    frame = run.topics[NEEDLE_TOPIC].sort_index()
    t = np.asarray(frame.index, dtype=float)
    m = (t >= ins.t_start_s) & (t < ins.t_end_s)
    d = frame["depth_mm"].to_numpy(dtype=float)[m]
    f = frame["axial_force_n"].to_numpy(dtype=float)[m]
    ok = np.isfinite(d) & np.isfinite(f)
    if ok.sum() < MIN_INSERT_SAMPLES:
        return None
    return InsertSamples(t[m][ok], d[ok], f[ok])


def insert_phase_events(run: RunLike, ins: RigInsertion,
                        options: SegmentOptions | None = None) -> tuple[InsertionEvents, np.ndarray] | None:
    """:func:`insertion_events` of the ``/needle`` samples of the insert phase, as recorded (not retimed), and the
    time of each of those samples; None when the phase holds too few samples.

    :param options: a puncture drop and window given by the user (``--puncture-drop``, ``--puncture-window``); the
        defaults are the run summary's, so that without them both report the same punctures.
    """
    s = insert_samples(run, ins)
    return None if s is None else (_events(s, options or SegmentOptions()), s.t_s)


def _events(s: InsertSamples, opt: SegmentOptions) -> InsertionEvents:
    return insertion_events(s.depth_mm, s.force_n, puncture_drop_n=opt.puncture_drop_n,
                            window_mm=opt.puncture_window_mm)


def punctures_on_trace(ev: InsertionEvents, t_samples: np.ndarray, trace: NeedleTrace) -> list[PunctureEvent]:
    """The punctures of ``ev`` placed on ``trace``'s samples (by time), keeping the depths and forces found."""
    out = []
    for p in ev.punctures:
        i = int(np.clip(np.searchsorted(trace.t_s, t_samples[p.index]), 0, len(trace) - 1))
        j = int(np.clip(np.searchsorted(trace.t_s, t_samples[min(p.trough_index, t_samples.size - 1)]), i + 1,
                        len(trace) - 1))
        out.append(PunctureEvent(index=i, t_s=float(t_samples[p.index]), depth_mm=p.depth_mm, force_n=p.force_n,
                                 drop_n=p.drop_n, trough_index=j))
    return out


@dataclass(frozen=True)
class MeasuredRun:
    """A run as the analysis segments it: its trace, the options for it and, for a rig trial, its punctures."""

    trace: NeedleTrace
    options: SegmentOptions
    #: The run summary's punctures placed on the trace (a rig trial); None: found by the segmentation.
    punctures: list[PunctureEvent] | None = None
    #: The depth is registered to the surface (a rig trial).
    registered: bool = False
    #: A rig trial's insert-phase samples: the run summary's figures are taken on them, and so are compare's.
    insert: InsertSamples | None = None


def measured_run(run: RunLike, options: SegmentOptions | None = None, name: str | None = None) -> MeasuredRun:
    """The trace of ``run`` with how to segment it: a rig trial with its protocol speed, the surface at depth 0
    and its insert phase's punctures (what ``compare`` and ``fit`` both use); anything else with ``options``."""
    trace = trace_from_run(run, name)
    opt = options or SegmentOptions()
    ins = rig_insertion(run)
    samples = insert_samples(run, ins) if ins is not None else None
    if ins is None or samples is None:
        return MeasuredRun(trace, opt)
    return MeasuredRun(trace, replace(opt, surface_depth_mm=0.0, speed_mm_s=ins.speed_mm_s,
                                      stroke_window_s=(ins.t_start_s, ins.t_end_s)),
                       punctures_on_trace(_events(samples, opt), samples.t_s, trace), registered=True,
                       insert=samples)
