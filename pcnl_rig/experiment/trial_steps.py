"""One trial, phase by phase, and what happens after a trip in it — the runner's trial loop.

A trial's recording is open from before the first phase to after the arm is at rest; its ``run_stop`` says how the
trial ended and where the needle was left.  A recording that fails mid-trial trips the run (the runner's
``on_failure`` hook); its file then cannot be finished, which is expected and recorded in the series file instead.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from pcnl_rig.errors import DeviceFault, RigTimeoutError, SafetyTrip
from pcnl_rig.experiment.after_trip import decide_retraction, needle_left, needle_out, series_goes_on
from pcnl_rig.experiment.contact_check import check_contact
from pcnl_rig.experiment.fusion import FORCE_CATCH_UP_S
from pcnl_rig.experiment.interrupt import Interrupted
from pcnl_rig.experiment.metrics import TrialMetrics, insertion_metrics
from pcnl_rig.experiment.plan import Phase, Trial, move_duration_s, site_pose, tip_depth_mm
from pcnl_rig.experiment.results import TrialResult
from pcnl_rig.experiment.status import Status
from pcnl_rig.experiment.zeroing import zero_sensor
from pcnl_rig.paths import inside, path_component
from pcnl_rig.recording.recorder import Recorder, RecordingError
from pcnl_rig.timebase import monotonic_ns, wall_ns

if TYPE_CHECKING:
    from pcnl_rig.experiment.runner import Runner

log = logging.getLogger(__name__)

#: A move may take this much longer than planned before it counts as stuck (factor, plus a fixed margin).
TIMEOUT_FACTOR, TIMEOUT_MARGIN_S = 1.5, 3.0
#: A move counts as arrived when the TCP is this close to its target (mm).
ARRIVAL_TOLERANCE_MM = 2.0
#: After a trip, wait this long at most for the arm to come to rest before deciding what next (s).
STOP_SETTLE_TIMEOUT_S = 2.0
#: Pulling out after a trip, the tip may go this much deeper than it already is before the depth monitor trips (mm).
RETRACT_DEPTH_MARGIN_MM = 1.0
#: The runner's loop period while a move runs (s); a trip wakes it at once.
LOOP_PERIOD_S = 0.02


def _quietly(rec: Recorder, write: Callable[[Recorder], None]) -> None:
    """Write to a recording that may have failed (after a recording trip nothing more reaches its file)."""
    try:
        write(rec)
    except RecordingError as err:
        log.debug("not recorded (%s)", err)


def _figures_of_a_tripped_insertion(trial: Trial, samples: np.ndarray, deepest_state_mm: float) -> TrialMetrics:
    """The run summary's figures of an insertion a trip ended, or none if they cannot be computed.

    They are for the record; the trip's handling (the pull-out, the reason, the series' rule) must go on whatever
    the samples are: once a short stroke's samples raised here, and the trial recorded the ValueError as its reason
    instead of the trip, without the retraction the protocol asked for.
    """
    try:
        return insertion_metrics(samples[:, 0], samples[:, 1], trial.depth_mm, deepest_state_mm)
    except Exception:
        log.exception("%s: the figures of the tripped insertion could not be computed (%d samples); the trip is "
                      "handled without them", trial.label, samples.shape[0])
        return TrialMetrics()


class TrialSteps:
    """Runs trials for a :class:`~pcnl_rig.experiment.runner.Runner` (its monitor, streams, recorders, display)."""

    def __init__(self, runner: Runner) -> None:
        self.r = runner

    # -------------------------------------------------------------------- trial
    def run_trial(self, trial: Trial, results: list[TrialResult]) -> TrialResult:
        r = self.r
        path = inside(r.out_dir, r.out_dir / f"{path_component(trial.slug)}.mcap")
        r._trial = trial
        site = trial.site
        r.monitor.arm(depth_of=lambda s: tip_depth_mm(site, s.tcp_pose))
        if r._predictor is not None and trial.index not in r.curves:
            r.curves[trial.index] = r._predictor(trial)  # before any motion: the model takes a moment
        t0 = monotonic_ns()
        result = TrialResult(trial, Status.FAIL, "the trial did not finish", path, start_wall_ns=wall_ns())
        results.append(result)  # before anything can fail, so the index always has the row
        rec = r.recorder(path, r.meta.trial_start(trial, r.fusion.offset, r.devices),
                         **({"view": r._view} if r._view is not None else {}))
        try:
            with rec:
                r.fusion.recorder = rec
                try:
                    self._phases(trial, rec, result)
                except SafetyTrip:
                    self.after_trip(trial, rec, result)
                except (Interrupted, KeyboardInterrupt):
                    self.stop_and_settle()  # motion first: the file closes with the arm at rest in it
                    self._end(rec, result, Status.ABORT, r.interrupt.reason, retracted=False)
                    raise
                except BaseException as err:
                    self.stop_and_settle()
                    self._end(rec, result, Status.FAIL, f"{type(err).__name__}: {err}", retracted=False)
                    raise
                finally:
                    r.fusion.flush()  # the trial's last force samples into its recording
                    r.fusion.recorder = None
                    r.fusion.take_insertion()
                    result.duration_s = (monotonic_ns() - t0) / 1e9
        except RecordingError as err:
            if result.trip is None or result.trip.monitor != "recording":
                raise
            # Expected: the disk that failed mid-trial cannot take the file's footer either.
            result.reason += f"; {path.name} could not be finished ({err})"
            if isinstance(err.__context__, (Interrupted, KeyboardInterrupt)):
                raise err.__context__ from None  # a signal while pulling out still ends the series as abort
        return result

    def _phases(self, trial: Trial, rec: Recorder, result: TrialResult) -> None:
        for phase in trial.phases:
            self.run_phase(trial, phase, rec, result)
        why = self._no_contact_reason(trial, result)
        status = Status.NO_CONTACT if why else Status.SUCCESS
        self._end(rec, result, status, why, retracted=True, **result.metrics.as_fields())

    def _no_contact_reason(self, trial: Trial, result: TrialResult) -> str:
        """Why the needle met no gel (the runner's ``contact_check``, else :func:`.check_contact`), or ``""``."""
        r, samples = self.r, result.insertion
        if samples is None:
            return ""
        if r.contact_check is not None:
            return r.contact_check(trial, samples)
        result.contact = check_contact(samples[:, 0], samples[:, 1], noise_sd_n=r.fusion.noise_sd_n,
                                       zero_samples=r.plan.protocol.zeroing.samples,
                                       predicted=r.curves.get(trial.index))
        return result.contact.reason() if result.contact.no_contact else ""

    def _end(self, rec: Recorder, result: TrialResult, status: Status, reason: str, *, retracted: bool,
             **fields: object) -> None:
        """Settle the result and write the trial's ``run_stop`` (with where the needle was left)."""
        depth = self.r.fusion.depth_mm
        result.status, result.reason, result.retracted = status, reason, retracted
        result.end_depth_mm, result.needle_left = depth, needle_left(depth)
        _quietly(rec, lambda x: x.stop(status.recorded, reason, trial_status=str(status), retracted=retracted,
                                       needle_left=result.needle_left, end_depth_mm=depth,
                                       signal=self.r.interrupt.signal_name, **fields))

    def run_phase(self, trial: Trial, phase: Phase, rec: Recorder, result: TrialResult) -> None:
        r = self.r
        r._check_trip()  # a trip between phases (a failed recording, too) must not start the next phase
        r._phase, r._phase_t0 = phase.name, monotonic_ns() / 1e9
        fields: dict[str, Any] = {"duration_s": phase.duration_s, "end_depth_mm": phase.end_depth_mm}
        if phase.target is not None:
            fields.update(target=phase.target.as_list(), speed_mm_s=phase.speed_mm_s, accel_mm_s2=phase.accel_mm_s2)
        rec.phase(phase.name, trial=trial.index, **fields)
        if phase.name == "zero":
            r.monitor.set_force_check(False)
            try:
                result.offset = zero_sensor(r.fusion, r.plan.protocol.zeroing.samples, r._poll)
            finally:
                r.monitor.set_force_check(True)
            rec.event("note", "zero_offset", trial=trial.index, offset=list(result.offset.as_tuple()))
        elif phase.name == "insert":
            self._record_prediction(trial, rec)
            r.fusion.collect_insertion()
            r._move(phase, rec, trial)
            self._wait_for_the_strokes_last_forces(trial)
            r._check_trip()  # a trip while waiting is the insert's
            deepest = r.fusion.insertion_deepest_mm
            samples = r.fusion.take_insertion()
            result.insertion = samples
            curve = r.curves.get(trial.index)
            predicted = curve.at_depths(samples[:, 0]) if curve is not None else None
            result.metrics = insertion_metrics(samples[:, 0], samples[:, 1], trial.depth_mm, deepest, predicted)
        elif phase.target is not None:
            r._move(phase, rec, trial)
        else:
            r._wait(phase.duration_s)
        r._remaining_s -= phase.duration_s

    def _wait_for_the_strokes_last_forces(self, trial: Trial) -> None:
        """Let the force samples up to the insert's end arrive before its samples are taken (bounded).

        Taken as soon as the move was done, a stroke whose last samples were still on their way (the sensor's reader
        held off the CPU; seen under load for the last 85 ms of a 40 mm/s stroke) had a run summary without its
        deepest millimetres: its peak force and steady phase short of the end.
        """
        fusion = self.r.fusion
        end = fusion.state
        if end is None or fusion.wait_for_force_through(end.t_mono_ns) or self.r.monitor.tripped.is_set():
            return
        log.warning("%s: no force sample measured after the insert's end arrived within %.1f s; its figures use the "
                    "samples there are", trial.label, FORCE_CATCH_UP_S)

    def _record_prediction(self, trial: Trial, rec: Recorder) -> None:
        """The model's curve on ``/model/prediction``, its time zero at the start of the insertion, at the model's
        own step: ``compare`` reads it on depth, and at 100 Hz it missed the puncture's sharp peak."""
        curve = self.r.curves.get(trial.index)
        if curve is None or curve.t_s.size < 2:
            return
        t0 = monotonic_ns()
        for i in range(curve.t_s.size):
            rec.record_prediction(t0 + int(float(curve.t_s[i]) * 1e9), depth_mm=float(curve.depth_mm[i]),
                                  axial_force_n=float(curve.axial_force_n[i]))

    # --------------------------------------------------------------------- move
    def move(self, phase: Phase, rec: Recorder, trial: Trial) -> None:
        """Start ``phase``'s move and wait for the driver to report it done, watching trips and signals."""
        r = self.r
        assert phase.target is not None and r.rig is not None
        robot, target = r.rig.robot, phase.target
        _quietly(rec, lambda x: x.event("command", "move_linear", trial=trial.index, phase=phase.name,
                                        target=target.as_list(), speed_mm_s=phase.speed_mm_s,
                                        accel_mm_s2=phase.accel_mm_s2))
        r._check_trip()
        robot.start_move(target, phase.speed_mm_s / 1000.0, phase.accel_mm_s2 / 1000.0)
        timeout_s = phase.duration_s * TIMEOUT_FACTOR + TIMEOUT_MARGIN_S
        deadline = monotonic_ns() + int(timeout_s * 1e9)
        while True:
            r._check_trip()
            r._check_interrupt()
            if robot.motion_done():
                break
            if monotonic_ns() > deadline:
                raise RigTimeoutError(f"{trial.label}: {phase.name} did not finish within {timeout_s:.1f} s "
                                      f"(planned {phase.duration_s:.1f} s for {phase.distance_mm:.0f} mm at "
                                      f"{phase.speed_mm_s:g} mm/s): check the speed slider on the teach pendant is "
                                      "at 100 % and nothing else commands the arm")
            r._show()
            r.monitor.tripped.wait(LOOP_PERIOD_S)
        r._check_trip()
        state = robot.latest_state()
        if state is not None:
            p = state.tcp_pose
            miss = 1000.0 * math.dist((p.x, p.y, p.z), (target.x, target.y, target.z))
            if miss > ARRIVAL_TOLERANCE_MM:
                raise DeviceFault(f"{trial.label}: {phase.name}: the arm stopped {miss:.1f} mm from its target")

    # --------------------------------------------------------------- after a trip
    def after_trip(self, trial: Trial, rec: Recorder, result: TrialResult) -> None:
        """The arm was stopped by the monitor: let it come to rest, record the numbers, apply the protocol's rule."""
        r = self.r
        self.wait_still(STOP_SETTLE_TIMEOUT_S)
        trip = r.monitor.trip
        assert trip is not None
        phase = r._phase
        result.trip = trip
        reason = f"safety trip ({trip.monitor}) in {phase}: {trip.message}"
        _quietly(rec, lambda x: x.event("safety_trip", trip.monitor, trial=trial.index, phase=phase,
                                        **trip.as_fields()))
        deepest = r.fusion.insertion_deepest_mm
        samples = r.fusion.take_insertion()
        if phase == "insert" and samples.shape[0] > 1:
            result.metrics = _figures_of_a_tripped_insertion(trial, samples, deepest)
        decision = decide_retraction(r.plan.protocol.after_trip, trip, phase)
        retracted = False
        if needle_out(r.fusion.depth_mm):
            pass  # already out of the gel: holding is as good as retracting
        elif decision.retract and not r.interrupt.requested:
            try:
                retracted = self._retract(trial, rec, blind=decision.blind)
            except Interrupted:
                # A signal while pulling out: stop where we are; the trial failed on its trip, the series aborts.
                self.stop_quietly()
                self._end(rec, result, Status.FAIL, f"{reason}; retraction interrupted ({r.interrupt.reason})",
                          retracted=False, **trip.as_fields())
                raise
        elif decision.why_not:
            _quietly(rec, lambda x: x.event("note", "no_retract", trial=trial.index, reason=decision.why_not))
        self._end(rec, result, Status.FAIL, reason, retracted=retracted, **trip.as_fields())
        result.series_goes_on, result.series_stop_why = series_goes_on(r.plan.protocol.series.on_trip, trip,
                                                                       result.end_depth_mm)
        r.progress.message(f"{trial.label}: needle {result.needle_left}")

    def _retract(self, trial: Trial, rec: Recorder, *, blind: bool) -> bool:
        """Pull the needle out along its axis to the travel height, still watched by every monitor that can watch.

        Right after a force trip the force is at the protocol's limit by definition, so while pulling out the force
        monitor enforces the rig file's hard limit instead; a force beyond even that leaves the needle where it is.
        Likewise after a depth trip the tip is past the depth limit: pulling out, it may not go any deeper than it
        already is (plus :data:`RETRACT_DEPTH_MARGIN_MM`).
        ``blind``: the force stream is silent, so neither its limit nor its staleness can be watched.
        """
        r = self.r
        assert r.rig is not None
        ret = r.plan.protocol.retraction
        hard = r.config.limits.max_force_n
        if not blind and abs(r.fusion.force_n) > hard:
            _quietly(rec, lambda x: x.event("note", "no_retract", trial=trial.index, reason=f"force "
                                            f"{r.fusion.force_n:.2f} N beyond the rig's hard limit {hard:g} N"))
            return False
        target = site_pose(trial.site, (r.plan.travel_z_m - trial.site.surface[2]) * 1000.0)
        state = r.rig.robot.latest_state()
        here = state.tcp_pose if state is not None else target
        distance = 1000.0 * math.dist((here.x, here.y, here.z), (target.x, target.y, target.z))
        phase = Phase("retract", move_duration_s(distance, ret.speed_mm_s, ret.acceleration_mm_s2), target,
                      ret.speed_mm_s, ret.acceleration_mm_s2, distance)
        protocol_limits = r.monitor.limits
        deepest = max(r.fusion.depth_mm, r.monitor.trip.max_depth_after_mm if r.monitor.trip else -math.inf)
        depth_limit = max(protocol_limits.max_depth_mm, deepest + RETRACT_DEPTH_MARGIN_MM)
        r.monitor.limits = replace(protocol_limits, max_force_n=hard, max_depth_mm=depth_limit)
        r.monitor.arm(watch_force=not blind)
        _quietly(rec, lambda x: x.phase("retract_after_trip", trial=trial.index, max_force_n=hard, blind=blind))
        try:
            r._move(phase, rec, trial)
        except SafetyTrip as err:
            again = err
            _quietly(rec, lambda x: x.event("safety_trip", again.monitor, trial=trial.index,
                                            phase="retract_after_trip", value=again.value, limit=again.limit,
                                            message=str(again)))
            self.wait_still(STOP_SETTLE_TIMEOUT_S)
            return False
        except (RigTimeoutError, DeviceFault) as err:
            self.stop_quietly()
            why = str(err)
            _quietly(rec, lambda x: x.event("note", "no_retract", trial=trial.index, reason=why))
            return False
        finally:
            r.monitor.limits = protocol_limits
        return True

    # ------------------------------------------------------------------ stopping
    def wait_still(self, timeout_s: float) -> None:
        r = self.r
        if r.rig is None:
            return
        deadline = monotonic_ns() + int(timeout_s * 1e9)
        while monotonic_ns() < deadline and not r.rig.robot.motion_done():
            r._tick.wait(LOOP_PERIOD_S)

    def stop_and_settle(self) -> None:
        """Stop, then wait (bounded) for the arm to be at rest, never raising: used on the way out."""
        self.stop_quietly()
        try:
            self.wait_still(STOP_SETTLE_TIMEOUT_S)
        except Exception as err:  # a broken link must not mask the error that brought us here
            log.error("waiting for the arm to stop failed: %s", err)

    def stop_quietly(self) -> None:
        if self.r.rig is None:
            return  # never connected: nothing can be moving
        try:
            self.r.rig.robot.stop()
        except Exception as err:  # on the way out nothing may mask the original cause; the driver's watchdog holds
            log.error("stopping the arm failed: %s", err)
