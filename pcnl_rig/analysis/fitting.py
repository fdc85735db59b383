"""Fit the Okamura-type structure to one or more measured insertions, with confidence intervals.

One least-squares problem over three phases of every run, solved with :func:`scipy.optimize.least_squares`:

- contact (loading): ``f = a1·x + a2·x²`` with ``x = depth − x0ᵢ``;
- steady advance: ``f = f_c + (C_p + b_p·v)·L``;
- retraction: ``f = −(C_n + b_n·|v|)·L``, with ``L = depth − x0ᵢ`` the shaft length in tissue,

sharing one contact depth ``x0ᵢ`` and force offsets per run (nuisance parameters: one offset absorbs the error of
the zero taken before motion, another the offset left during retraction; a threshold-detected contact is late by
threshold / stiffness, and the shaft length of every phase depends on the contact depth).  Fitting the phases
jointly carries the uncertainty of ``x0ᵢ`` into the friction terms; fitted one after the other, the friction
intervals come out too narrow.  Each phase's residuals are weighted by its own noise level (a first unweighted pass
measures it).

The puncture threshold is the stiffness force at each run's puncture peak, averaged over runs.  Velocity terms are
fitted only when the runs span more than one speed (with one speed they are not identifiable and are fixed at 0).

Confidence intervals come from the Jacobian, ``cov = s²·(JᵀJ)⁻¹``.  Residuals of measured forces are strongly
autocorrelated at 1 kHz, which would make those intervals far too narrow, so the covariance is inflated by
``n / n_eff`` with ``n_eff = n·(1 − ρ)/(1 + ρ)`` from the lag-1 autocorrelation ρ of each phase's residuals (an
AR(1) approximation, applied as a weight).  For white noise ρ ≈ 0 and nothing changes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import optimize, stats
from threadpoolctl import threadpool_limits

from pcnl_rig.analysis.okamura import UNITS, OkamuraParams
from pcnl_rig.analysis.phases import Phase, PunctureEvent, Segmentation, SegmentOptions, segment
from pcnl_rig.analysis.trace import NeedleTrace
from pcnl_rig.errors import RigError

#: Speeds differing by less than this ratio count as one speed (velocity terms not identifiable).
_SPEED_SPREAD = 1.2
#: With one nominal speed, velocity terms are still fitted when this fraction of the advance samples is slower than
#: nominal / _SPEED_SPREAD (the deceleration at depth spans the speeds from nominal to zero).
_SLOW_FRACTION = 0.03


@dataclass(frozen=True)
class Estimate:
    """One fitted quantity with its standard error and 95 % confidence interval."""

    value: float
    stderr: float
    ci_low: float
    ci_high: float
    fitted: bool = True  # False when fixed (not identifiable from these runs)
    method: str = "jacobian"  # where the interval comes from: jacobian | jackknife | between-run | fixed

    def contains(self, x: float) -> bool:
        return self.ci_low <= x <= self.ci_high


@dataclass(frozen=True)
class OkamuraFit:
    """Result of :func:`fit_okamura`: the parameters, their uncertainty and how well the structure fits."""

    params: OkamuraParams
    estimates: dict[str, Estimate]
    runs: tuple[str, ...]
    contact_depths_mm: dict[str, float]
    residual_rms_n: dict[str, float]  # per stage: contact, advance, retraction
    n_samples: dict[str, int]
    notes: tuple[str, ...] = field(default=())
    #: Fitted parameters these runs do not pin down: interval wider than the value, or the value on its bound.
    poorly_determined: tuple[str, ...] = field(default=())
    #: The least-squares solution (shared parameter names, full vector), to start refits of a subset from.
    solution: tuple[tuple[str, ...], np.ndarray] | None = field(default=None, repr=False, compare=False)

    def table(self) -> list[dict[str, object]]:
        """Rows ``name, value, stderr, ci_low, ci_high, unit, fitted`` for printing and reports."""
        return [{"name": k, "value": e.value, "stderr": e.stderr, "ci_low": e.ci_low, "ci_high": e.ci_high,
                 "unit": UNITS.get(k, ""), "fitted": e.fitted, "ci": e.method} for k, e in self.estimates.items()]


@dataclass(frozen=True)
class _RunData:
    trace: NeedleTrace
    seg: Segmentation
    force: np.ndarray  # baseline removed


def _run_data(traces: Sequence[NeedleTrace], segs: Sequence[Segmentation]) -> list[_RunData]:
    """Each run with its segmentation and its force less the baseline before motion."""
    return [_RunData(t, s, t.force_n - s.baseline_n) for t, s in zip(traces, segs, strict=True)]


def _lag1(residual_blocks: Sequence[np.ndarray]) -> float:
    """Pooled lag-1 autocorrelation of residuals, each block a contiguous run of samples."""
    num = den = 0.0
    for r in residual_blocks:
        if r.size > 2:
            r = r - r.mean()
            num += float(np.dot(r[1:], r[:-1]))
            den += float(np.dot(r, r))
    return float(np.clip(num / den, 0.0, 0.999)) if den > 0 else 0.0


def _estimate(value: float, se: float, dof: float) -> Estimate:
    t = float(stats.t.ppf(0.975, dof))
    return Estimate(value, se, value - t * se, value + t * se)


def _fixed(value: float = 0.0) -> Estimate:
    return Estimate(value, 0.0, value, value, fitted=False, method="fixed")


def _contact_window(d: _RunData, lead_mm: float) -> np.ndarray:
    """Indices of the loading phase plus up to ``lead_mm`` of approach before the detected contact."""
    seg, tr = d.seg, d.trace
    stop = seg.first_puncture.index if seg.first_puncture else seg.insertion_end_index
    start = seg.contact_index
    lo_depth = tr.depth_mm[seg.contact_index] - lead_mm
    while start > 0 and tr.depth_mm[start - 1] >= lo_depth and seg.labels[start - 1] == str(Phase.APPROACH):
        start -= 1
    return np.arange(start, stop + 1)


@dataclass
class _Block:
    """The samples of one phase of one run that enter the fit."""

    stage: str  # "contact", "advance" or "retraction"
    run: int
    depth: np.ndarray
    speed: np.ndarray  # |velocity|
    force: np.ndarray
    weight: float = 1.0


class _Problem:
    """Parameter vector layout and residuals of the joint fit."""

    def __init__(self, blocks: list[_Block], n_runs: int, multi_speed: bool, has_retraction: bool,
                 linear_loading: bool = False, retract_speeds: bool | None = None) -> None:
        self.blocks = blocks
        self.n_runs = n_runs
        names = ["a1_n_per_mm", "cutting_force_n", "friction_n_per_mm"]
        if not linear_loading:
            names.insert(1, "a2_n_per_mm2")
        if multi_speed:
            names.append("damping_n_s_per_mm2")
        if has_retraction:
            names.append("retract_friction_n_per_mm")
            if multi_speed if retract_speeds is None else retract_speeds:
                names.append("retract_damping_n_s_per_mm2")
        self.names = names
        self.idx = {n: i for i, n in enumerate(names)}
        self.n_shared = len(names)

    def _get(self, p: np.ndarray, name: str) -> float:
        i = self.idx.get(name)
        return float(p[i]) if i is not None else 0.0

    def block_residual(self, p: np.ndarray, b: _Block) -> np.ndarray:
        x = np.maximum(b.depth - p[self.n_shared + b.run], 0.0)
        g = self._get
        if b.stage == "contact":
            model = g(p, "a1_n_per_mm") * x + g(p, "a2_n_per_mm2") * x * x
        elif b.stage == "advance":
            model = g(p, "cutting_force_n") + (g(p, "friction_n_per_mm") + g(p, "damping_n_s_per_mm2") * b.speed) * x
        else:
            model = -(g(p, "retract_friction_n_per_mm") + g(p, "retract_damping_n_s_per_mm2") * b.speed) * x
        return b.weight * (model + p[self._offset_col(b)] - b.force)

    def _offset_col(self, b: _Block) -> int:
        # Retraction has its own offset: after an insertion the force does not return to the zero taken before it
        # (the liver runs rest at -0.1 to -0.3 N once withdrawn), and one shared offset would bias the cutting force.
        k = 2 if b.stage == "retraction" else 1
        return self.n_shared + k * self.n_runs + b.run

    def residual(self, p: np.ndarray) -> np.ndarray:
        return np.concatenate([self.block_residual(p, b) for b in self.blocks])

    def _block_jacobian(self, p: np.ndarray, b: _Block) -> np.ndarray:
        jac = np.zeros((b.depth.size, p.size))
        x0_col = self.n_shared + b.run
        raw = b.depth - p[x0_col]
        inside = raw > 0
        x = np.where(inside, raw, 0.0)
        g = self._get

        def put(name: str, col: np.ndarray) -> None:
            i = self.idx.get(name)
            if i is not None:
                jac[:, i] = col

        if b.stage == "contact":
            put("a1_n_per_mm", x)
            put("a2_n_per_mm2", x * x)
            slope = g(p, "a1_n_per_mm") + 2 * g(p, "a2_n_per_mm2") * x
        elif b.stage == "advance":
            put("cutting_force_n", np.ones_like(x))
            put("friction_n_per_mm", x)
            put("damping_n_s_per_mm2", b.speed * x)
            slope = g(p, "friction_n_per_mm") + g(p, "damping_n_s_per_mm2") * b.speed
        else:
            put("retract_friction_n_per_mm", -x)
            put("retract_damping_n_s_per_mm2", -b.speed * x)
            slope = -(g(p, "retract_friction_n_per_mm") + g(p, "retract_damping_n_s_per_mm2") * b.speed)
        jac[:, x0_col] = -slope * inside
        jac[:, self._offset_col(b)] = 1.0
        return b.weight * jac

    def jacobian(self, p: np.ndarray) -> np.ndarray:
        """Analytic Jacobian of :meth:`residual` (the model is piecewise polynomial in p)."""
        return np.vstack([self._block_jacobian(p, b) for b in self.blocks])


#: Each phase of each run enters the fit with at most this many samples (evenly thinned).  1 kHz data carries far
#: more samples than information (neighbours are strongly correlated); the AR(1) correction accounts for what is kept.
MAX_BLOCK_SAMPLES = 1500


def _thin(idx: np.ndarray) -> np.ndarray:
    step = -(-idx.size // MAX_BLOCK_SAMPLES)  # ceiling division
    return idx[::step] if step > 1 else idx


#: The retraction enters the fit once the tip has come back this far from its deepest point (mm): over the first
#: millimetres the shaft's friction turns from holding the needle in to resisting its withdrawal (static friction,
#: the tissue's shear, the arm accelerating), a transition the Coulomb structure does not have; fitted, it pulled a
#: one-run gel fit's retraction friction to 0 against the 0.026 N/mm the record shows at depth.
RETRACTION_REVERSAL_MM = 3.0


def _blocks(data: list[_RunData], lead_mm: float, retraction_unpunctured: bool = False) -> list[_Block]:
    """:param retraction_unpunctured: fit the retraction of runs without a detected puncture too (when no run has
        one: the drop hid in the noise, the shaft was still in the tissue)."""
    out: list[_Block] = []
    for i, d in enumerate(data):
        tr = d.trace
        speed = np.abs(tr.velocity_mm_s)
        w = _thin(_contact_window(d, lead_mm))
        if w.size:  # a puncture found before a late (threshold-detected) contact leaves no loading samples
            out.append(_Block("contact", i, tr.depth_mm[w], speed[w], d.force[w]))
        if d.seg.first_puncture is None and not retraction_unpunctured:
            continue
        m = _thin(np.flatnonzero(d.seg.mask(Phase.ADVANCE)))
        if m.size > 10:
            out.append(_Block("advance", i, tr.depth_mm[m], speed[m], d.force[m]))
        deepest = float(tr.depth_mm[d.seg.insertion_end_index])
        m = _thin(np.flatnonzero(d.seg.mask(Phase.RETRACTION) & (tr.depth_mm > d.seg.contact_depth_mm - lead_mm)
                                 & (tr.depth_mm < deepest - RETRACTION_REVERSAL_MM)))
        if m.size > 10:
            out.append(_Block("retraction", i, tr.depth_mm[m], speed[m], d.force[m]))
    return out


def _spans_speeds(blocks: list[_Block], stage: str) -> bool:
    """Do the samples of ``stage`` span more than one speed: runs at different speeds, or enough samples slower than
    the median (an arm accelerating or stopping inside the phase)?"""
    bl = [b for b in blocks if b.stage == stage and b.speed.size]
    if not bl:
        return False
    medians = np.array([float(np.median(b.speed)) for b in bl])
    if medians.min() > 0 and medians.max() / medians.min() > _SPEED_SPREAD:
        return True
    return _slow_fraction(blocks, float(np.median(medians)), stage) >= _SLOW_FRACTION


def _slow_fraction(blocks: list[_Block], speed: float, stage: str = "advance") -> float:
    adv = [b.speed for b in blocks if b.stage == stage]
    v = np.concatenate(adv) if adv else np.zeros(0)
    return float(np.mean((v < speed / _SPEED_SPREAD) & (v > 0.05 * speed))) if v.size else 0.0


def _initial(problem: _Problem, data: list[_RunData]) -> np.ndarray:
    """A start near the optimum from linear fits with the detected contact depths."""
    p = np.zeros(problem.n_shared + 3 * problem.n_runs)
    p[problem.n_shared:problem.n_shared + problem.n_runs] = [d.seg.contact_depth_mm for d in data]
    for stage, cols, names in (("contact", lambda x, v: [x, x * x], ("a1_n_per_mm", "a2_n_per_mm2")),
                               ("advance", lambda x, v: [np.ones_like(x), x], ("cutting_force_n",
                                                                              "friction_n_per_mm")),
                               ("retraction", lambda x, v: [-x], ("retract_friction_n_per_mm",))):
        bl = [b for b in problem.blocks if b.stage == stage]
        if not bl or names[0] not in problem.idx:
            continue
        xs = [np.maximum(b.depth - p[problem.n_shared + b.run], 0) for b in bl]
        a = np.concatenate([np.column_stack(cols(x, b.speed)) for x, b in zip(xs, bl, strict=True)])
        coef = np.linalg.lstsq(a, np.concatenate([b.force for b in bl]), rcond=None)[0]
        for name, c in zip(names, coef, strict=True):
            if name in problem.idx:
                p[problem.idx[name]] = c
    return p


def _solve(problem: _Problem, p0: np.ndarray, bounds: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    try:
        res = optimize.least_squares(problem.residual, np.clip(p0, bounds[0], bounds[1]), jac=problem.jacobian,
                                     method="trf", bounds=bounds, x_scale="jac")
    except ValueError as err:
        raise RigError(f"fit: least squares failed ({err})") from err
    if not res.success:
        raise RigError(f"fit: least squares did not converge ({res.message})")
    return np.asarray(res.x)


def _warm_start(problem: _Problem, warm: tuple[OkamuraFit, Sequence[int]]) -> np.ndarray | None:
    """The superset fit's solution restricted to these runs; None when its layout differs (other velocity terms)."""
    fit, runs = warm
    if fit.solution is None or fit.solution[0] != tuple(problem.names):
        return None
    names, full = fit.solution
    k, n = len(names), (full.size - len(names)) // 3
    idx = np.asarray(runs, dtype=int)
    return np.concatenate([full[:k], full[k + idx], full[k + n + idx], full[k + 2 * n + idx]])


def _reweight(problem: _Problem, p: np.ndarray) -> dict[str, float]:
    """Weight each phase by 1 / (σ·√inflation) of its residuals; returns the unweighted RMS per phase."""
    rms: dict[str, float] = {}
    for stage in ("contact", "advance", "retraction"):
        bl = [b for b in problem.blocks if b.stage == stage]
        if not bl:
            continue
        res = [problem.block_residual(p, b) / b.weight for b in bl]
        allr = np.concatenate(res)
        sigma = float(np.sqrt(np.mean(allr * allr)))
        rho = _lag1(res)
        rms[stage] = sigma
        for b in bl:
            b.weight = 1.0 / (max(sigma, 1e-12) * np.sqrt((1 + rho) / (1 - rho)))
    return rms


def fit_okamura(traces: Sequence[NeedleTrace], options: SegmentOptions | None = None,
                segmentations: Sequence[Segmentation] | None = None, lead_mm: float = 10.0,
                jackknife: bool = True) -> OkamuraFit:
    """Fit the Okamura-type structure jointly to ``traces``.

    :param segmentations: precomputed segmentations (same order); computed with ``options`` when omitted.
    :param lead_mm: approach travel before the detected contact included in the contact phase.
    :param jackknife: with three runs or more, also refit leaving out one run at a time and widen every interval
        to the jackknife's where that is wider.  The Jacobian interval covers measurement noise within runs; real
        tissue varies from run to run (the liver insertions do, by far more than their noise), and only a
        between-run estimate covers that.
    :raises RigError: when no run has a puncture, or there is too little data.
    """
    # One BLAS thread: the fit's matrices are a few thousand rows by tens of columns, where threads only cost, and
    # on the 2-core machine beside another numpy process (a benchmark, the test suite) OpenBLAS's threads fought
    # over the cores: the same 12-run fit took 108 s instead of 2 s.
    with threadpool_limits(1, user_api="blas"):
        return _fit_okamura(traces, options, segmentations, lead_mm, jackknife)


def _fit_okamura(traces: Sequence[NeedleTrace], options: SegmentOptions | None,
                 segmentations: Sequence[Segmentation] | None, lead_mm: float, jackknife: bool) -> OkamuraFit:
    segs = list(segmentations) if segmentations is not None else [segment(t, options) for t in traces]
    if not traces:
        raise RigError("fit: no runs given")
    if any(s.first_puncture is None for s in segs):
        fit, used = _fit_profiled(traces, segs, options, lead_mm, jackknife)
    else:
        fit, used = _fit(traces, options, segs, lead_mm), segs
        if jackknife and len(traces) >= 3:
            fit = _widen_by_jackknife(fit, traces, options, segs, lead_mm)
    return _bound_and_flag(_flag_lack_of_fit(fit, traces, used, lead_mm))


#: Parameters that cannot be negative (stiffness, cutting force, friction, damping, puncture threshold and depth).
NONNEGATIVE = ("a1_n_per_mm", "puncture_force_n", "puncture_depth_mm", "cutting_force_n", "friction_n_per_mm",
               "damping_n_s_per_mm2", "retract_friction_n_per_mm", "retract_damping_n_s_per_mm2")
#: A fitted value whose 95 % half-interval exceeds this fraction of it is reported as poorly determined.
POOR_RELATIVE = 1.0


def _bound_and_flag(fit: OkamuraFit) -> OkamuraFit:
    """Clip intervals of non-negative parameters at 0 and name the parameters the runs do not determine."""
    est = dict(fit.estimates)
    poor = []
    for k, e in est.items():
        if not e.fitted:
            continue
        if k in NONNEGATIVE and e.ci_low < 0:
            est[k] = replace(e, ci_low=0.0)
        half = 0.5 * (e.ci_high - e.ci_low)
        if not np.isfinite(half) or half > POOR_RELATIVE * abs(e.value) or (k in NONNEGATIVE and e.value <= 0) \
                or e.method.endswith("lack-of-fit"):
            poor.append(k)
    notes = list(fit.notes)
    if poor:
        notes.append(f"poorly determined by these runs (95 % interval wider than the value, or the value on its "
                     f"bound 0): {', '.join(poor)}; more runs, or runs at more speeds, would pin them down")
    return replace(fit, estimates=est, notes=tuple(notes), poorly_determined=tuple(poor))


def _widen_by_jackknife(fit: OkamuraFit, traces: Sequence[NeedleTrace], options: SegmentOptions | None,
                        segmentations: Sequence[Segmentation] | None, lead_mm: float,
                        shared_puncture: bool = False) -> OkamuraFit:
    segs = list(segmentations) if segmentations is not None else [segment(t, options) for t in traces]
    n = len(traces)
    samples: dict[str, list[float]] = {k: [] for k, e in fit.estimates.items() if e.fitted}
    for i in range(n):
        keep = [j for j in range(n) if j != i]
        try:
            sub = _fit([traces[j] for j in keep], options, [segs[j] for j in keep], lead_mm,
                       shared_puncture=shared_puncture, warm=(fit, keep))
        except RigError:
            return fit  # a run the fit cannot do without (e.g. the only puncture): keep the Jacobian intervals
        for k in samples:
            e = sub.estimates[k]
            if e.fitted:
                samples[k].append(e.value)
    widened = dict(fit.estimates)
    changed = []
    for k, vals in samples.items():
        if len(vals) != n:
            continue
        v = np.asarray(vals)
        se = float(np.sqrt((n - 1) / n * np.sum((v - v.mean()) ** 2)))
        e = fit.estimates[k]
        if se > e.stderr:
            t = float(stats.t.ppf(0.975, n - 1))
            widened[k] = Estimate(e.value, se, e.value - t * se, e.value + t * se, method="jackknife")
            changed.append(k)
    notes = list(fit.notes)
    if changed:
        notes.append(f"leave-one-run-out jackknife intervals (wider than the Jacobian's: the runs differ by more "
                     f"than their noise) for: {', '.join(changed)}")
    return replace(fit, estimates=widened, notes=tuple(notes))


@dataclass(frozen=True)
class _FitState:
    """What a profile needs of a full fit: the contact depths, the phase weights and the velocity-term choice."""

    contact_mm: np.ndarray
    weights: dict[str, float]
    multi_speed: bool
    retract_speeds: bool


def _fit(traces: Sequence[NeedleTrace], options: SegmentOptions | None,
         segmentations: Sequence[Segmentation] | None, lead_mm: float, *, shared_puncture: bool = False,
         state_out: list[_FitState] | None = None, warm: tuple[OkamuraFit, Sequence[int]] | None = None) -> OkamuraFit:
    """The joint fit.

    :param shared_puncture: the runs' punctures are one fitted depth below their contacts (see
        :func:`_fit_profiled`), not detected one by one: the threshold's interval is the fit's, not between-run.
    :param state_out: receives the fit's :class:`_FitState`.
    :param warm: a fit of a superset of these runs and the indices of these runs in it: its solution starts this
        one (a jackknife's refits converge in a few iterations instead of a hundred).
    """
    if not traces:
        raise RigError("fit: no runs given")
    segs = list(segmentations) if segmentations is not None else [segment(t, options) for t in traces]
    data = _run_data(traces, segs)
    notes: list[str] = []
    punctured = [d for d in data if d.seg.first_puncture is not None]
    if not punctured:
        # A puncture drop inside the sensor's noise (the gel's ~0.5 N on the FT300 at 100 Hz) is not found: the
        # whole insertion is then one loading curve, fitted as such with the retraction; the puncture and the
        # post-puncture terms are reported as not determined (see _no_puncture), not a reason to refuse the runs.
        notes.append("no puncture found in any run: the insertion is fitted as one loading curve; the puncture "
                     "threshold, cutting force and insertion friction are not determined by these runs")
    speeds = np.array([d.seg.speed_mm_s for d in punctured or data])
    blocks = _blocks(data, lead_mm, retraction_unpunctured=not punctured)
    has_retr = any(b.stage == "retraction" for b in blocks)
    if punctured and not any(b.stage == "advance" for b in blocks):
        raise RigError("fit: no steady advance after a puncture in any run; cutting and friction cannot be fitted")
    multi_speed = bool(speeds.max() / speeds.min() > _SPEED_SPREAD)
    slow = _slow_fraction(blocks, float(np.median(speeds)))
    if not multi_speed and slow >= _SLOW_FRACTION:
        multi_speed = True
        notes.append(f"all runs at one speed ({speeds.mean():.3g} mm/s), but {100 * slow:.0f} % of the advance is "
                     "slower (the arm decelerating at depth): velocity terms fitted from that (the retraction's "
                     "split between friction and damping rests on its own starts and stops)")
    elif not multi_speed:
        notes.append(f"all runs at one speed ({speeds.mean():.3g} mm/s): velocity terms b_p, b_n not identifiable, "
                     "fixed at 0 (the friction terms then include the velocity part at that speed)")
    # With the puncture fitted as one depth for all runs, the loading before it is a few samples per run at the
    # FT300's 100 Hz (seven at 20 mm/s): a curvature would be fitted to the noise (a2 = −0.73 N/mm² against a1 =
    # 1.9 N/mm on the gel), so the loading is a straight line there (the gel's springs in series are linear).
    retract_speeds = multi_speed and _spans_speeds(blocks, "retraction")
    if multi_speed and has_retr and not retract_speeds:
        notes.append("every retraction at one speed: the retraction's split between friction and damping is not "
                     "identifiable; retract_friction_n_per_mm is the retraction's resistance per length at that "
                     "speed (damping fixed at 0)")
    problem = _Problem(blocks, len(data), multi_speed, has_retr, linear_loading=shared_puncture,
                       retract_speeds=retract_speeds)

    # Each contact depth may move back from the detected one (detection is late by threshold / stiffness) to the start
    # of its window, never before it, and barely forward: unbounded, a long loading phase lets it wander off the data.
    k = problem.n_shared
    detected = np.array([d.seg.contact_depth_mm for d in data])
    first_contact = {b.run: float(b.depth[0]) for b in blocks if b.stage == "contact" and b.depth.size}
    floor = np.array([min(first_contact.get(i, d.seg.contact_depth_mm), d.seg.contact_depth_mm)
                      for i, d in enumerate(data)])
    free = np.full(len(data), np.inf)
    # Physical bounds: no negative stiffness, cutting force, friction or damping (a2 may bend either way).
    shared_lo = np.array([-np.inf if n == "a2_n_per_mm2" else 0.0 for n in problem.names])
    lo = np.concatenate([shared_lo, floor, -free, -free])
    hi = np.concatenate([np.full(k, np.inf), detected + 0.05 * lead_mm, free, free])
    start = _warm_start(problem, warm) if warm is not None else None
    p = _solve(problem, _initial(problem, data) if start is None else start, (lo, hi))
    _reweight(problem, p)
    p = _solve(problem, p, (lo, hi))
    rms = _reweight(problem, p)
    r = problem.residual(p)
    jac = problem.jacobian(p)
    n, m = r.size, p.size
    if n <= m:
        raise RigError(f"fit: {n} samples for {m} parameters; need more data")
    s2 = float(np.dot(r, r)) / (n - m)
    if state_out is not None:
        state_out.append(_FitState(p[k:k + len(data)].copy(),
                                   {b.stage: b.weight for b in problem.blocks}, multi_speed, retract_speeds))
    cov = _covariance(jac, s2)
    n_eff = float(sum((b.weight * rms_val) ** 2 * b.depth.size for b in problem.blocks
                      for st, rms_val in rms.items() if st == b.stage))
    dof = max(1.0, n_eff - m)

    estimates: dict[str, Estimate] = {}
    for name in ("a1_n_per_mm", "a2_n_per_mm2", "cutting_force_n", "friction_n_per_mm", "damping_n_s_per_mm2",
                 "retract_friction_n_per_mm", "retract_damping_n_s_per_mm2"):
        i = problem.idx.get(name)
        if i is not None:
            estimates[name] = _estimate(float(p[i]), float(np.sqrt(cov[i, i])), dof)
        elif name == "retract_friction_n_per_mm":
            notes.append("no retraction in these runs: retraction friction not fitted (set to the insertion friction)")
            estimates[name] = _fixed(float(p[problem.idx["friction_n_per_mm"]]))
        elif name == "retract_damping_n_s_per_mm2":
            # Without a retraction: like the friction, the insertion's value; with one at one speed, 0 (as fitted).
            estimates[name] = _fixed(0.0 if has_retr else estimates["damping_n_s_per_mm2"].value)
        else:
            estimates[name] = _fixed()
    if punctured:
        estimates.update(_puncture(data, problem, p, cov, dof, notes, shared_puncture))
    else:
        estimates.update(_no_puncture(data, problem, p, estimates))
    params = _params_of(estimates)
    if punctured and len(data) > len(punctured):
        notes.append(f"{len(data) - len(punctured)} run(s) without a puncture used for the stiffness phase only")
    counts: dict[str, int] = {}
    for b in problem.blocks:
        counts[b.stage] = counts.get(b.stage, 0) + b.depth.size
    contact = {d.trace.name: float(p[k + i]) for i, d in enumerate(data)}
    order = ("a1_n_per_mm", "a2_n_per_mm2", "puncture_force_n", "puncture_depth_mm", "cutting_force_n",
             "friction_n_per_mm", "damping_n_s_per_mm2", "retract_friction_n_per_mm", "retract_damping_n_s_per_mm2")
    fit = OkamuraFit(params=params, estimates={o: estimates[o] for o in order}, runs=tuple(t.name for t in traces),
                     contact_depths_mm=contact, residual_rms_n=rms, n_samples=counts, notes=tuple(notes),
                     solution=(tuple(problem.names), p.copy()))
    return fit


#: Singular values (of the column-scaled Jacobian) below this fraction of the largest are directions the data do not
#: determine: a variance along them would be set by rounding (a poorly determined gel fit once gave negative ones).
_RANK_TOLERANCE = 1e-6


def _covariance(jac: np.ndarray, s2: float) -> np.ndarray:
    """The parameters' covariance, s² (JᵀJ)⁻¹, with NaN for each parameter in a direction the data do not determine.

    The columns are scaled to unit length first: the parameters span N/mm² to mm.  A parameter no sample depends on
    (the retraction offset of a run without a usable retraction) has a zero column and variance 0: it is a nuisance
    left where it started, not a reason to call the rest undetermined.
    """
    m = jac.shape[1]
    cov = np.zeros((m, m))
    active = np.flatnonzero(np.any(jac != 0.0, axis=0))
    if active.size == 0:
        return cov
    scale = 1.0 / np.linalg.norm(jac[:, active], axis=0)
    _, sv, vt = np.linalg.svd(jac[:, active] * scale, full_matrices=False)
    keep = sv > _RANK_TOLERANCE * sv[0]
    sub = (vt[keep].T / sv[keep] ** 2) @ vt[keep] * np.outer(scale, scale) * s2
    undetermined = np.any(np.abs(vt[~keep]) > 1e-3, axis=0)
    sub[undetermined, :] = np.nan
    sub[:, undetermined] = np.nan
    cov[np.ix_(active, active)] = sub
    return cov


def _puncture_at_depth(trace: NeedleTrace, seg: Segmentation, below_contact_mm: float) -> Segmentation:
    """``seg`` with a puncture of no visible drop ``below_contact_mm`` past its contact: the loading before it, the
    insertion after it labelled steady advance (a drop hidden in the sensor's noise)."""
    c, end = seg.contact_index, seg.insertion_end_index
    d = trace.depth_mm
    past = np.flatnonzero(d[c:end + 1] >= seg.contact_depth_mm + below_contact_mm)
    i = min(c + (int(past[0]) if past.size else end - c), max(c, end - 2))
    labels = seg.labels.copy()
    labels[c:i] = str(Phase.CONTACT)
    labels[i:i + 2] = str(Phase.PUNCTURE)
    labels[i + 2:end + 1] = str(Phase.ADVANCE)
    event = PunctureEvent(index=i, t_s=float(trace.t_s[i]), depth_mm=float(d[i]), force_n=float("nan"), drop_n=0.0,
                          trough_index=i + 1)
    return replace(seg, labels=labels, punctures=(event,))


#: Δχ² of a 95 % profile interval for one parameter (χ² with one degree of freedom).
_PROFILE_CHI2 = float(stats.chi2.ppf(0.95, 1))
#: The profiled puncture depth is not placed closer than this to the deepest point of the shortest stroke (mm): the
#: advance after it must hold enough samples for cutting force and friction.
_PROFILE_TAIL_MM = 3.0


def _profile_grid(max_mm: float) -> np.ndarray:
    """Candidate puncture depths below contact (mm): fine where gel and tissue puncture, coarser beyond."""
    fine = np.arange(0.1, 5.0, 0.1)
    mid = np.arange(5.0, 20.0, 0.5)
    far = np.arange(20.0, max(max_mm, 20.0), 2.0)
    grid = np.concatenate([fine, mid, far])
    return grid[grid <= max_mm]


def _chi2_at(traces: Sequence[NeedleTrace], segs: Sequence[Segmentation], depth_mm: float, lead_mm: float,
             ref: _FitState) -> float:
    """The fit's weighted residual sum of squares with every run's puncture ``depth_mm`` below its contact, the
    contact depths and phase weights held at ``ref``'s (the rest is then linear least squares: fast)."""
    data = _run_data(traces, [_puncture_at_depth(t, s, depth_mm) for t, s in zip(traces, segs, strict=True)])
    blocks = _blocks(data, lead_mm)
    problem = _Problem(blocks, len(data), ref.multi_speed, any(b.stage == "retraction" for b in blocks),
                       linear_loading=True, retract_speeds=ref.retract_speeds)
    for b in blocks:
        b.weight = ref.weights.get(b.stage, 1.0)
    p = np.zeros(problem.n_shared + 3 * problem.n_runs)
    p[problem.n_shared:problem.n_shared + problem.n_runs] = ref.contact_mm
    jac = problem.jacobian(p)
    cols = np.r_[0:problem.n_shared, problem.n_shared + problem.n_runs:p.size]
    target = -problem.residual(p)  # the weighted forces (every linear parameter at 0)
    coef, *_ = np.linalg.lstsq(jac[:, cols], target, rcond=None)
    r = target - jac[:, cols] @ coef
    return float(r @ r)


def _fit_profiled(traces: Sequence[NeedleTrace], segs: list[Segmentation], options: SegmentOptions | None,
                  lead_mm: float, jackknife: bool) -> tuple[OkamuraFit, list[Segmentation]]:
    """The fit when the puncture is not seen in every run: its depth below the contact is profiled.

    On the FT300 at 100 Hz the gel's ~1 N puncture drop lies near or inside the noise band, so a detector finds it in
    some runs and not in others (and now and then finds a false one).  The puncture is then a parameter of the fit:
    one depth below the contact for every run (the gel punctures at the same indentation; at 100 Hz the few tenths of
    a millimetre it moves with speed are less than a sample), chosen by least squares over a grid, with a profile
    interval (every depth whose χ² is within 3.84 of the best).  The intervals of all parameters are the union of
    their intervals over that set, so the uncertainty of where the loading ends is carried into the puncture force,
    the cutting force and the friction.  A profile that stays flat to the deepest depth says the runs show no
    puncture at all: one loading curve (see :func:`_no_puncture`).
    """
    strokes = [float(t.depth_mm[s.insertion_end_index] - s.contact_depth_mm) for t, s in zip(traces, segs,
                                                                                               strict=True)]
    grid = _profile_grid(min(strokes) - _PROFILE_TAIL_MM)
    unpunctured = [replace(s, punctures=()) for s in segs]
    if grid.size < 3:
        return _fit(traces, options, unpunctured, lead_mm), unpunctured  # too short a stroke: one loading curve
    best = 2.0 if grid[-1] > 2.0 else float(grid[grid.size // 2])
    chi2 = np.zeros(grid.size)
    for _ in range(2):  # contact depths and weights from a full fit at the current best, then the profile again
        # The reference fit keeps the loading's curvature: the profile holds its contact depths fixed, and held at
        # those of a straight-loading fit instead it lost the seeded gel series' puncture (the fit tests' and the
        # truth test's read no puncture, or none determined).
        out: list[_FitState] = []
        _fit(traces, None, [_puncture_at_depth(t, s, best) for t, s in zip(traces, segs, strict=True)], lead_mm,
             state_out=out)
        chi2 = np.array([_chi2_at(traces, segs, float(x), lead_mm, out[0]) for x in grid])
        best = float(grid[int(np.argmin(chi2))])
    accepted = grid[chi2 - chi2.min() <= _PROFILE_CHI2]
    lo_mm, hi_mm = float(accepted.min()), float(accepted.max())
    if hi_mm >= grid[-1] and best >= grid[-1] - 2.0:
        # The best reading has no puncture within the strokes: one loading curve (the detections, some runs' only,
        # are not borne out by the others).
        return _fit(traces, options, unpunctured, lead_mm), unpunctured

    def at(depth: float) -> tuple[list[Segmentation], OkamuraFit]:
        s = [_puncture_at_depth(t, sg, depth) for t, sg in zip(traces, segs, strict=True)]
        return s, _fit(traces, options, s, lead_mm, shared_puncture=True)

    best_segs, fit = at(best)
    if jackknife and len(traces) >= 3:
        fit = _widen_by_jackknife(fit, traces, options, best_segs, lead_mm, shared_puncture=True)
    ends = [at(x)[1] for x in {lo_mm, hi_mm} - {best}]
    est = dict(fit.estimates)
    for k, e in est.items():
        if not e.fitted:
            continue
        lows = [e.ci_low, *(f.estimates[k].ci_low for f in ends if f.estimates[k].fitted)]
        highs = [e.ci_high, *(f.estimates[k].ci_high for f in ends if f.estimates[k].fitted)]
        if min(lows) < e.ci_low or max(highs) > e.ci_high:
            est[k] = replace(e, ci_low=float(np.nanmin(lows)), ci_high=float(np.nanmax(highs)),
                             method=f"{e.method}+profile")
    # The depth itself: the profile interval, widened by half a sample's travel at the fastest run.
    step = max(float(np.median(np.diff(t.depth_mm[s.contact_index:s.insertion_end_index + 1])))
               for t, s in zip(traces, segs, strict=True))
    # Below the detected (a rig trial's: registered) contact, as every record shows depths; not below the fitted
    # contact, which a speed-dependent force at the first touch (the tip's contact damping) moves off the surface.
    # The interval reaches one grid step past the accepted depths (the profile resolves no finer), and past the two
    # samples the puncture itself takes out of the fit at the fastest run.
    spacing = float(np.max(np.diff(grid[(grid >= lo_mm - 1e-9) & (grid <= hi_mm + 1.0)]), initial=0.1))
    est["puncture_depth_mm"] = Estimate(best, float("nan"), max(0.0, lo_mm - spacing),
                                        hi_mm + spacing + 2.0 * step, method="profile")
    undetermined_low = lo_mm <= grid[0]
    notes = [f"the puncture is not seen in every run (its drop is near the sensor's noise band): its depth below the "
             f"contact is fitted, one for all runs, {best:.2f} mm (profile interval {lo_mm:.2f}–{hi_mm:.2f} mm); "
             "the other intervals are their union over that range",
             *(n for n in fit.notes if not n.startswith("one punctured run"))]
    if undetermined_low:
        notes.append("the loading before the puncture is too short to resolve (the profile reaches the contact): "
                     "stiffness and puncture threshold are not determined by these runs")
        for k in ("a1_n_per_mm", "a2_n_per_mm2", "puncture_force_n"):
            est[k] = _undetermined(est[k].value)
    return replace(fit, params=_params_of(est), estimates=est, notes=tuple(notes)), best_segs


#: Width of the depth bins over which the advance's residuals are averaged for the lack-of-fit check (mm).
LACK_OF_FIT_BIN_MM = 5.0
#: The check's significance: below this p-value the advance departs from the structure more than noise explains.
LACK_OF_FIT_P = 1e-4
#: The advance's force parameters, which a lack of fit leaves describing an average rather than one tissue.
_ADVANCE_PARAMETERS = ("cutting_force_n", "friction_n_per_mm", "damping_n_s_per_mm2")
_RETRACTION_PARAMETERS = ("retract_friction_n_per_mm", "retract_damping_n_s_per_mm2")


def _flag_lack_of_fit(fit: OkamuraFit, traces: Sequence[NeedleTrace], segs: Sequence[Segmentation],
                      lead_mm: float) -> OkamuraFit:
    """Test whether the advance's and the retraction's residuals, averaged over depth bins and pooled over runs, stay
    within what their own scatter allows (χ² over the bins); where they do not, the one-layer structure does not
    describe the tissue (a second layer, a change of gel), and its cutting force and friction are an average, not a
    property: their intervals say nothing of that, so the parameters are reported as poorly determined, with a note.

    On a two-layer tissue recorded on the simulated rig the fit otherwise gave a cutting force of 0.25 N [0.19, 0.31]
    for layers of 0.5 and 1.0 N, without a word.
    """
    if fit.solution is None:
        return fit
    names, p = fit.solution
    data = _run_data(traces, segs)
    blocks = _blocks(data, lead_mm)
    problem = _Problem(blocks, len(data), "damping_n_s_per_mm2" in names, "retract_friction_n_per_mm" in names,
                       linear_loading="a2_n_per_mm2" not in names,
                       retract_speeds="retract_damping_n_s_per_mm2" in names)
    if tuple(problem.names) != tuple(names):
        return fit
    est, notes = dict(fit.estimates), list(fit.notes)
    for stage, label, keys in (("advance", "steady advance", _ADVANCE_PARAMETERS),
                               ("retraction", "retraction", _RETRACTION_PARAMETERS)):
        found = _depth_bin_chi2(problem, p, [b for b in blocks if b.stage == stage])
        if found is None:
            continue
        chi2, used, worst = found
        notes.append(f"the {label} departs from the one-layer structure more than its noise allows (χ² = {chi2:.0f} "
                     f"over {used} depth bins of {LACK_OF_FIT_BIN_MM:g} mm, most at {worst:g}–"
                     f"{worst + LACK_OF_FIT_BIN_MM:g} mm below the contact): a second layer or a change of tissue? "
                     "Its force parameters are then an average over the depth, and their intervals do not cover that")
        for k in keys:
            if est[k].fitted:
                est[k] = replace(est[k], method=f"{est[k].method}+lack-of-fit")
    return replace(fit, estimates=est, notes=tuple(notes))


def _without_line(x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``r`` less its least-squares line in ``x`` (as is when too short or too narrow to fit one)."""
    if x.size < 3 or np.ptp(x) <= 0:
        return r - r.mean() if r.size else r
    a = np.column_stack([np.ones_like(x), x])
    return r - a @ np.linalg.lstsq(a, r, rcond=None)[0]


def _depth_bin_chi2(problem: _Problem, p: np.ndarray, blocks: list[_Block]) -> tuple[float, int, float] | None:
    """(χ², bins used, start of the worst bin in mm) when the blocks' residuals depart from the structure over depth
    (p < :data:`LACK_OF_FIT_P`), else None."""
    if not blocks:
        return None
    xs = [b.depth - p[problem.n_shared + b.run] for b in blocks]
    # Each run's own straight line in depth taken out first: runs that differ in their friction (real tissue does,
    # the jackknife covers that) leave lines, a second layer leaves a step or a bend common to the runs that reach it.
    res = [_without_line(xi, problem.block_residual(p, b) / b.weight) for xi, b in zip(xs, blocks, strict=True)]
    x, r = np.concatenate(xs), np.concatenate(res)
    bins = np.floor(x / LACK_OF_FIT_BIN_MM).astype(int)
    # The scatter the bin means are held to: the residuals about their own bin's mean (the noise, and whatever
    # varies within a bin), not about the structure, whose misfit would otherwise inflate its own yardstick.
    means = {int(k): float(r[bins == k].mean()) for k in np.unique(bins)}
    within = [ri - np.array([means[int(k)] for k in np.floor(xi / LACK_OF_FIT_BIN_MM).astype(int)])
              for ri, xi in zip(res, xs, strict=True)]
    rho = _lag1(within)
    w = np.concatenate(within)
    scale = float(np.mean(w * w)) * (1 + rho) / (1 - rho)
    chi2, used, worst, worst_z = 0.0, 0, 0.0, 0.0
    for k in np.unique(bins):
        m = bins == k
        if m.sum() >= 10 and scale > 0:
            z2 = float(r[m].mean() ** 2 / (scale / m.sum()))
            chi2 += z2
            used += 1
            if z2 > worst_z:
                worst, worst_z = float(k) * LACK_OF_FIT_BIN_MM, z2
    dof = used - 2  # the force at the contact and the friction per length take two
    if dof < 2 or stats.chi2.sf(chi2, dof) >= LACK_OF_FIT_P:
        return None
    return chi2, used, worst


def _params_of(estimates: dict[str, Estimate]) -> OkamuraParams:
    """The parameter set the estimates give (what is written to the fitted TOML)."""
    return OkamuraParams(**{k: e.value for k, e in estimates.items()})


def _undetermined(value: float) -> Estimate:
    nan = float("nan")
    return Estimate(value, nan, nan, nan, fitted=False, method="none")


def _no_puncture(data: list[_RunData], problem: _Problem, p: np.ndarray,
                 estimates: dict[str, Estimate]) -> dict[str, Estimate]:
    """Without a detected puncture: values that let the model reproduce the fitted runs, each marked not determined.

    The threshold is put at the loading force of the deepest travel (the runs show only that it is not lower); the
    insertion friction takes the retraction's (the same shaft in the same tissue; 0 without a retraction) and the
    cutting force 0 — the loading curve has absorbed both.
    """
    k = problem.n_shared
    a1 = float(p[problem.idx["a1_n_per_mm"]])
    a2 = float(p[problem.idx["a2_n_per_mm2"]]) if "a2_n_per_mm2" in problem.idx else 0.0
    xs = [float(d.trace.depth_mm[d.seg.insertion_end_index] - p[k + i]) for i, d in enumerate(data)]
    xp = max(xs)
    retract = estimates["retract_friction_n_per_mm"]
    return {"puncture_force_n": _undetermined(max(a1 * xp + a2 * xp * xp, 0.0)),
            "puncture_depth_mm": _undetermined(xp),
            "cutting_force_n": _undetermined(0.0),
            "friction_n_per_mm": _undetermined(retract.value if retract.fitted else 0.0),
            "damping_n_s_per_mm2": _undetermined(0.0)}


def _puncture(data: list[_RunData], problem: _Problem, p: np.ndarray, cov: np.ndarray, dof: float,
              notes: list[str], shared: bool = False) -> dict[str, Estimate]:
    """Puncture threshold = the stiffness force at each run's puncture peak, averaged over runs.

    :param shared: the punctures are one fitted depth below each contact: the runs' thresholds differ only by their
        contact depths, so their spread says nothing of run-to-run variation; the interval is the fit's own.
    """
    k = problem.n_shared
    ia1, ia2 = problem.idx["a1_n_per_mm"], problem.idx.get("a2_n_per_mm2")
    a1, a2 = float(p[ia1]), (float(p[ia2]) if ia2 is not None else 0.0)
    fp_vals, fp_var, xp_vals, grads = [], [], [], []
    for i, d in enumerate(data):
        if d.seg.first_puncture is None:
            continue
        j = d.seg.first_puncture.index
        # The threshold was crossed between the last sample on the rising curve and the first after the drop.
        xp = 0.5 * (d.trace.depth_mm[j] + d.trace.depth_mm[min(j + 1, len(d.trace) - 1)]) - p[k + i]
        grad = np.zeros(p.size)
        grad[ia1], grad[k + i] = xp, -(a1 + 2 * a2 * xp)
        if ia2 is not None:
            grad[ia2] = xp * xp
        fp_vals.append(a1 * xp + a2 * xp * xp)
        fp_var.append(float(grad @ cov @ grad))
        xp_vals.append(float(xp))
        grads.append(grad)
    n_p = len(fp_vals)
    fp, xp_mean = float(np.mean(fp_vals)), float(np.mean(xp_vals))
    if shared:
        grad_mean = np.mean(grads, axis=0)  # the mean threshold's gradient: its variance with the covariances
        nan = float("nan")
        return {"puncture_force_n": _estimate(fp, float(np.sqrt(max(float(grad_mean @ cov @ grad_mean), 0.0))), dof),
                "puncture_depth_mm": Estimate(xp_mean, nan, nan, nan)}
    if n_p >= 2:
        se_fp = float(np.sqrt(np.var(fp_vals, ddof=1) / n_p + np.mean(fp_var) / n_p))
        se_xp = float(np.std(xp_vals, ddof=1) / np.sqrt(n_p))
        est_fp, est_xp = _estimate(fp, se_fp, n_p - 1.0), _estimate(xp_mean, se_xp, n_p - 1.0)
        return {"puncture_force_n": replace(est_fp, method="between-run"),
                "puncture_depth_mm": replace(est_xp, method="between-run")}
    notes.append("one punctured run: the puncture threshold's interval covers the fit's uncertainty only, "
                 "not run-to-run variation")
    nan = float("nan")
    return {"puncture_force_n": _estimate(fp, float(np.sqrt(fp_var[0])), dof),
            "puncture_depth_mm": Estimate(xp_mean, nan, nan, nan, fitted=False, method="none")}
