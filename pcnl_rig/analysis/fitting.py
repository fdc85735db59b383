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

    def table(self) -> list[dict[str, object]]:
        """Rows ``name, value, stderr, ci_low, ci_high, unit, fitted`` for printing and reports."""
        return [{"name": k, "value": e.value, "stderr": e.stderr, "ci_low": e.ci_low, "ci_high": e.ci_high,
                 "unit": UNITS.get(k, ""), "fitted": e.fitted, "ci": e.method} for k, e in self.estimates.items()]


@dataclass(frozen=True)
class _RunData:
    trace: NeedleTrace
    seg: Segmentation
    force: np.ndarray  # baseline removed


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

    def __init__(self, blocks: list[_Block], n_runs: int, multi_speed: bool, has_retraction: bool) -> None:
        self.blocks = blocks
        self.n_runs = n_runs
        names = ["a1_n_per_mm", "a2_n_per_mm2", "cutting_force_n", "friction_n_per_mm"]
        if multi_speed:
            names.append("damping_n_s_per_mm2")
        if has_retraction:
            names.append("retract_friction_n_per_mm")
            if multi_speed:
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


def _blocks(data: list[_RunData], lead_mm: float, retraction_unpunctured: bool = False) -> list[_Block]:
    """:param retraction_unpunctured: fit the retraction of runs without a detected puncture too (when no run has
        one: the drop hid in the noise, the shaft was still in the tissue)."""
    out: list[_Block] = []
    for i, d in enumerate(data):
        tr = d.trace
        speed = np.abs(tr.velocity_mm_s)
        w = _thin(_contact_window(d, lead_mm))
        out.append(_Block("contact", i, tr.depth_mm[w], speed[w], d.force[w]))
        if d.seg.first_puncture is None and not retraction_unpunctured:
            continue
        m = _thin(np.flatnonzero(d.seg.mask(Phase.ADVANCE)))
        if m.size > 10:
            out.append(_Block("advance", i, tr.depth_mm[m], speed[m], d.force[m]))
        m = _thin(np.flatnonzero(d.seg.mask(Phase.RETRACTION) & (tr.depth_mm > d.seg.contact_depth_mm - lead_mm)))
        if m.size > 10:
            out.append(_Block("retraction", i, tr.depth_mm[m], speed[m], d.force[m]))
    return out


def _slow_fraction(blocks: list[_Block], speed: float) -> float:
    adv = [b.speed for b in blocks if b.stage == "advance"]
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
    fit = _fit(traces, options, segmentations, lead_mm)
    if jackknife and len(traces) >= 3:
        fit = _widen_by_jackknife(fit, traces, options, segmentations, lead_mm)
    return _bound_and_flag(fit)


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
        if not np.isfinite(half) or half > POOR_RELATIVE * abs(e.value) or (k in NONNEGATIVE and e.value <= 0):
            poor.append(k)
    notes = list(fit.notes)
    if poor:
        notes.append(f"poorly determined by these runs (95 % interval wider than the value, or the value on its "
                     f"bound 0): {', '.join(poor)}; more runs, or runs at more speeds, would pin them down")
    return replace(fit, estimates=est, notes=tuple(notes), poorly_determined=tuple(poor))


def _widen_by_jackknife(fit: OkamuraFit, traces: Sequence[NeedleTrace], options: SegmentOptions | None,
                        segmentations: Sequence[Segmentation] | None, lead_mm: float) -> OkamuraFit:
    segs = list(segmentations) if segmentations is not None else [segment(t, options) for t in traces]
    n = len(traces)
    samples: dict[str, list[float]] = {k: [] for k, e in fit.estimates.items() if e.fitted}
    for i in range(n):
        keep = [j for j in range(n) if j != i]
        try:
            sub = _fit([traces[j] for j in keep], options, [segs[j] for j in keep], lead_mm)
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
    return OkamuraFit(fit.params, widened, fit.runs, fit.contact_depths_mm, fit.residual_rms_n, fit.n_samples,
                      tuple(notes))


def _fit(traces: Sequence[NeedleTrace], options: SegmentOptions | None,
         segmentations: Sequence[Segmentation] | None, lead_mm: float, *, loading_seen: bool = True) -> OkamuraFit:
    """The joint fit.  ``loading_seen=False`` (a puncture read at the contact): the loading curve rests on the one or
    two samples before that puncture, so the stiffness and the contact depths are held where the fit put them when
    the intervals are computed (the reading places the puncture at the contact; it does not measure either)."""
    if not traces:
        raise RigError("fit: no runs given")
    segs = list(segmentations) if segmentations is not None else [segment(t, options) for t in traces]
    data = [_RunData(t, s, t.force_n - s.baseline_n) for t, s in zip(traces, segs, strict=True)]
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
    problem = _Problem(blocks, len(data), multi_speed, has_retr)

    # Each contact depth may move back from the detected one (detection is late by threshold / stiffness) to the start
    # of its window, never before it, and barely forward: unbounded, a long loading phase lets it wander off the data.
    k = problem.n_shared
    detected = np.array([d.seg.contact_depth_mm for d in data])
    floor = np.array([b.depth[0] for b in blocks if b.stage == "contact"])
    free = np.full(len(data), np.inf)
    # Physical bounds: no negative stiffness, cutting force, friction or damping (a2 may bend either way).
    shared_lo = np.array([-np.inf if n == "a2_n_per_mm2" else 0.0 for n in problem.names])
    lo = np.concatenate([shared_lo, floor, -free, -free])
    hi = np.concatenate([np.full(k, np.inf), detected + 0.05 * lead_mm, free, free])
    p = _solve(problem, _initial(problem, data), (lo, hi))
    _reweight(problem, p)
    p = _solve(problem, p, (lo, hi))
    rms = _reweight(problem, p)
    r = problem.residual(p)
    jac = problem.jacobian(p)
    n, m = r.size, p.size
    if n <= m:
        raise RigError(f"fit: {n} samples for {m} parameters; need more data")
    s2 = float(np.dot(r, r)) / (n - m)
    if not loading_seen:
        # Free, a1 and a2 trade against the contact depth on those samples, and the contact depth against the cutting
        # force in the advance (F = cutting + friction · (depth − contact)): that chain left a gel fit's cutting
        # force without an interval (NaN for 0.475 N on tests/analysis/data/gel-rig-trial-loaded.csv.gz).
        jac[:, [problem.idx["a1_n_per_mm"], problem.idx["a2_n_per_mm2"]]] = 0.0
        jac[:, problem.n_shared:problem.n_shared + problem.n_runs] = 0.0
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
    estimates.update(_puncture(data, problem, p, cov, dof, notes) if punctured else _no_puncture(data, problem, p,
                                                                                               estimates))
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
                     contact_depths_mm=contact, residual_rms_n=rms, n_samples=counts, notes=tuple(notes))
    return fit if punctured else _better_with_puncture_at_contact(fit, traces, segs, options, lead_mm)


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


def _puncture_at_contact(trace: NeedleTrace, seg: Segmentation) -> Segmentation:
    """``seg`` with a puncture of no drop at its contact: the insertion after it labelled steady advance."""
    c, end = seg.contact_index, seg.insertion_end_index
    labels = seg.labels.copy()
    labels[c:c + 2] = str(Phase.PUNCTURE)
    labels[c + 2:end + 1] = str(Phase.ADVANCE)
    event = PunctureEvent(index=c, t_s=float(trace.t_s[c]), depth_mm=seg.contact_depth_mm, force_n=0.0, drop_n=0.0,
                          trough_index=c + 1)
    return replace(seg, labels=labels, punctures=(event,))


def _sum_squares(fit: OkamuraFit) -> float:
    return sum(r * r * fit.n_samples.get(stage, 0) for stage, r in fit.residual_rms_n.items())


def _better_with_puncture_at_contact(loading: OkamuraFit, traces: Sequence[NeedleTrace], segs: list[Segmentation],
                                     options: SegmentOptions | None, lead_mm: float) -> OkamuraFit:
    """Without a detected puncture, the other reading of the data: a puncture too small to leave the noise band,
    right at the contact (the gel on the FT300: its ~0.5 N drop within 1.5 mm), then cutting and friction.  The
    reading whose residuals are smaller is kept; in this one the puncture and the loading before it are not
    determined."""
    at_contact = [_puncture_at_contact(t, sg) for t, sg in zip(traces, segs, strict=True)]
    try:
        early = _fit(traces, options, at_contact, lead_mm, loading_seen=False)
    except RigError:
        return loading
    if _sum_squares(early) >= _sum_squares(loading):
        return loading
    est = dict(early.estimates)
    # The loading before a puncture at the contact is not seen: the stiffness comes from the one-curve reading (the
    # only loading these runs show), the threshold is that curve's force at the early reading's puncture depth, all
    # marked not determined.  The early reading's own a1, a2 rest on no samples (1257 N/mm and a 508 N threshold
    # were written for a gel recording).
    a1, a2 = loading.estimates["a1_n_per_mm"].value, loading.estimates["a2_n_per_mm2"].value
    xp = max(est["puncture_depth_mm"].value, 0.0)
    est["a1_n_per_mm"], est["a2_n_per_mm2"] = _undetermined(a1), _undetermined(a2)
    est["puncture_force_n"] = _undetermined(max(a1 * xp + a2 * xp * xp, 0.0))
    est["puncture_depth_mm"] = _undetermined(xp)
    note = ("no puncture found in any run: read as a puncture smaller than the noise band at the contact (it fits "
            "better than one loading curve); cutting force and friction are fitted from the contact on, the puncture "
            "threshold and depth are not determined by these runs")
    rest = tuple(n for n in early.notes if not n.startswith("one punctured run"))  # no puncture was seen
    return replace(early, params=_params_of(est), estimates=est, notes=(note, *rest))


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
    a1, a2 = float(p[problem.idx["a1_n_per_mm"]]), float(p[problem.idx["a2_n_per_mm2"]])
    xs = [float(d.trace.depth_mm[d.seg.insertion_end_index] - p[k + i]) for i, d in enumerate(data)]
    xp = max(xs)
    retract = estimates["retract_friction_n_per_mm"]
    return {"puncture_force_n": _undetermined(max(a1 * xp + a2 * xp * xp, 0.0)),
            "puncture_depth_mm": _undetermined(xp),
            "cutting_force_n": _undetermined(0.0),
            "friction_n_per_mm": _undetermined(retract.value if retract.fitted else 0.0),
            "damping_n_s_per_mm2": _undetermined(0.0)}


def _puncture(data: list[_RunData], problem: _Problem, p: np.ndarray, cov: np.ndarray, dof: float,
              notes: list[str]) -> dict[str, Estimate]:
    """Puncture threshold = the stiffness force at each run's puncture peak, averaged over runs."""
    k = problem.n_shared
    ia1, ia2 = problem.idx["a1_n_per_mm"], problem.idx["a2_n_per_mm2"]
    a1, a2 = float(p[ia1]), float(p[ia2])
    fp_vals, fp_var, xp_vals = [], [], []
    for i, d in enumerate(data):
        if d.seg.first_puncture is None:
            continue
        j = d.seg.first_puncture.index
        # The threshold was crossed between the last sample on the rising curve and the first after the drop.
        xp = 0.5 * (d.trace.depth_mm[j] + d.trace.depth_mm[min(j + 1, len(d.trace) - 1)]) - p[k + i]
        grad = np.zeros(p.size)
        grad[ia1], grad[ia2], grad[k + i] = xp, xp * xp, -(a1 + 2 * a2 * xp)
        fp_vals.append(a1 * xp + a2 * xp * xp)
        fp_var.append(float(grad @ cov @ grad))
        xp_vals.append(float(xp))
    n_p = len(fp_vals)
    fp, xp_mean = float(np.mean(fp_vals)), float(np.mean(xp_vals))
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
