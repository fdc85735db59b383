"""The runner: a state machine executing a validated plan on a connected rig, safely, recording every trial.

States (:class:`~pcnl_rig.experiment.status.RunState`): ``idle → connecting → preflight → running → stopping →
done``.  Per trial: travel to above the site, approach to the stand-off, settle, zero the sensor, insert at constant
speed, dwell, retract.  Each trial is recorded to its own MCAP file; the series has its own small MCAP file (events,
run_start / run_stop) and an index CSV.

Every exit path — success, safety trip, recording failure, exception, Ctrl-C, SIGTERM, SIGHUP — stops the arm, writes
a ``run_stop`` with status and reason to every file it can still write, and closes them (bluesky's one ``finally``).
What runs on the reader threads is :mod:`~pcnl_rig.experiment.fusion`; zeroing is
:mod:`~pcnl_rig.experiment.zeroing`; what follows a trip is decided by :mod:`~pcnl_rig.experiment.after_trip`; the
recordings' metadata is :mod:`~pcnl_rig.experiment.run_metadata`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from contextlib import AbstractContextManager, ExitStack
from pathlib import Path

import numpy as np

from pcnl_rig.config import RigConfig
from pcnl_rig.errors import DeviceFault, SafetyTrip
from pcnl_rig.experiment.dryrun import require_plan_ok
from pcnl_rig.experiment.fusion import StreamFusion
from pcnl_rig.experiment.index import write_index
from pcnl_rig.experiment.interrupt import Interrupted, InterruptGuard
from pcnl_rig.experiment.plan import Phase, Plan, Trial, plan_from_pose, tip_depth_mm
from pcnl_rig.experiment.predict import PredictedCurve
from pcnl_rig.experiment.progress import ProgressSink, ProgressSnapshot
from pcnl_rig.experiment.protocol import effective_workspace
from pcnl_rig.experiment.results import SeriesResult, TrialResult
from pcnl_rig.experiment.rig import Rig
from pcnl_rig.experiment.run_metadata import RunInfo, RunMetadata
from pcnl_rig.experiment.safety import SafetyLimits, SafetyMonitor, Trip
from pcnl_rig.experiment.status import RunState, Status
from pcnl_rig.experiment.trial_steps import TrialSteps
from pcnl_rig.experiment.zeroing import zero_sensor
from pcnl_rig.recording.recorder import LiveView, Recorder, RecordingError
from pcnl_rig.records import Pose, RobotState, WrenchSample
from pcnl_rig.timebase import monotonic_ns

log = logging.getLogger(__name__)

#: The runner's loop wakes this often to refresh the display and check for signals (s); trips wake it at once.
LOOP_PERIOD_S = 0.02
#: How long preflight waits for both streams (s).
PREFLIGHT_TIMEOUT_S = 5.0

RecorderFactory = Callable[..., Recorder]
Connector = Callable[[], AbstractContextManager[Rig]]
#: (trial, insertion samples as an (n, 2) array of depth mm, axial force N) → why there was no contact, or "".
ContactCheck = Callable[[Trial, np.ndarray], str]


def effective_limits(plan: Plan, config: RigConfig) -> SafetyLimits:
    """What the monitors enforce: the tighter of the protocol's and the rig's limits; staleness is the rig's alone."""
    lim = plan.protocol.limits
    return SafetyLimits(max_force_n=min(lim.max_force_n, config.limits.max_force_n),
                        max_depth_mm=min(lim.max_depth_mm, config.limits.max_depth_mm),
                        force_stale_s=config.limits.force_stale_s, robot_stale_s=config.limits.robot_stale_s,
                        workspace=effective_workspace(plan.protocol, config))


class Runner:
    """Executes a plan on a rig.

    :param rig: the connected rig (production adapters or the mock), or a function returning a context manager that
        connects it (:func:`~pcnl_rig.experiment.devices.connect_rig`) — then a failure to connect is recorded too.
    :param config: the rig file, required when ``rig`` is a connector.
    :param plan: a plan that passed every check (:func:`~pcnl_rig.experiment.dryrun.require_plan_ok`).
    :param out_dir: where the series' files go (created; must not exist or be empty).
    :param run_info: operator, notes, protocol file bytes (``protocol_bytes``) and anything else to record.
    :param recorder_factory: makes a :class:`Recorder` (path, run_start=…, attachments=…, on_failure=…, view=…).
    :param progress: the live display.
    :param interrupt: the signal guard (the runner installs one itself when not given).
    :param predictor: the model's curve for a trial, recorded on ``/model/prediction`` aligned with the insertion.
    :param contact_check: after a trial ran to the end, given its insertion's (depth, force) samples: a reason when the
        needle never touched the tissue (the trial is then ``no_contact``), else ``""``.
    """

    def __init__(self, rig: Rig | Connector, plan: Plan, out_dir: Path, run_info: RunInfo | None = None, *,
                 config: RigConfig | None = None, recorder_factory: RecorderFactory = Recorder,
                 progress: ProgressSink | None = None, interrupt: InterruptGuard | None = None,
                 view: LiveView | None = None, predictor: Callable[[Trial], PredictedCurve] | None = None,
                 contact_check: ContactCheck | None = None) -> None:
        self.rig: Rig | None = None
        self._connect: Connector | None = None
        if isinstance(rig, Rig):
            self.rig = rig
            config = rig.config
        elif config is None:
            raise TypeError("Runner: pass config= with a connector")
        else:
            self._connect = rig
        self.config: RigConfig = config
        self.plan = plan
        self.out_dir = Path(out_dir)
        self._recorder_factory = recorder_factory
        self.progress = progress or ProgressSink()
        self.interrupt = interrupt or InterruptGuard()
        self._view = view
        self._predictor = predictor
        self.contact_check = contact_check
        #: The model's curve of each trial (by trial index), when a predictor was given.
        self.curves: dict[int, PredictedCurve] = {}
        self.state = RunState.IDLE
        self._tick = threading.Event()  # never set: a timed wait for polling loops
        self._trial: Trial | None = None
        self._phase = ""
        self._phase_t0 = 0.0
        self._remaining_s = plan.duration_s
        self._failed = 0
        self.limits = effective_limits(plan, config)
        self.meta = RunMetadata(plan, config, self.limits, self.out_dir, dict(run_info or {}))
        first = plan.trials[0].site if plan.trials else plan.protocol.sites[0]
        self.monitor = SafetyMonitor(self.limits, self._stop_arm, lambda s: tip_depth_mm(first, s.tcp_pose),
                                     on_trip=self._on_trip)
        self.fusion = StreamFusion(self.monitor)
        self.steps = TrialSteps(self)
        self.trip_events: list[Trip] = []

    # ------------------------------------------------------------ reader threads
    def _stop_arm(self) -> int | None:
        return self.rig.robot.stop() if self.rig is not None else None

    def _on_trip(self, trip: Trip) -> None:
        self.trip_events.append(trip)

    def _on_state(self, state: RobotState) -> None:
        self.fusion.on_state(state)

    def _on_wrench(self, sample: WrenchSample) -> None:
        self.fusion.on_wrench(sample)

    def _on_record_failure(self, path: Path, err: BaseException) -> None:
        """A write failed (disk full …): a trial that cannot be recorded must not go on moving."""
        cause = err.__cause__ or err  # the recorder wraps the OSError in a RecordingError naming the file
        self.monitor.on_device_fault("recording", f"recording {path.name} failed ({type(cause).__name__}: {cause}); "
                                                  f"last depth {self.fusion.depth_mm:.1f} mm")

    def recorder(self, path: Path, run_start: dict[str, object], **kw: object) -> Recorder:
        """A recorder whose failure trips the run at once."""
        return self._recorder_factory(path, run_start=run_start, attachments=self.meta.attachments(),
                                      on_failure=lambda err: self._on_record_failure(path, err), **kw)

    @property
    def devices(self) -> dict[str, object]:
        return self.rig.identity if self.rig is not None else {}

    # --------------------------------------------------------------------- run
    def run(self) -> SeriesResult:
        """Run the whole series; never leaves the arm moving or a file without its ``run_stop``.

        :raises Exception: an unexpected error is recorded as ``fail`` in every open file, then re-raised.
        """
        self.out_dir.mkdir(parents=True, exist_ok=True)
        series_path = self.out_dir / "series.mcap"
        index_path = self.out_dir / "index.csv"
        results: list[TrialResult] = []
        status, reason = Status.FAIL, "the runner did not finish"
        self.monitor.watch_interrupt(self.interrupt)
        with self.interrupt, self.monitor, self.recorder(series_path, self.meta.series_start({})) as series, \
                ExitStack() as stack:
            try:
                if self._connect is not None:
                    self._set_state(RunState.CONNECTING, series)
                    self.rig = stack.enter_context(self._connect())
                self._set_state(RunState.PREFLIGHT, series)
                self._preflight(series)
                self._set_state(RunState.RUNNING, series)
                status, reason = self._run_trials(series, results, index_path)
            except (Interrupted, KeyboardInterrupt):
                status, reason = Status.ABORT, self.interrupt.reason
            except BaseException as err:
                status, reason = Status.FAIL, f"{type(err).__name__}: {err}"
                raise
            finally:
                self._set_state(RunState.STOPPING, series)
                self.steps.stop_quietly()
                self.monitor.disarm()  # disconnecting halts the control program: that is no trip
                try:
                    write_index(index_path, [r.index_row(self.out_dir) for r in results])
                except RecordingError as err:  # on the way out nothing may keep run_stop from being written
                    log.error("%s", err)
                    reason += f"; {err}"
                series.event("note", "series_end", status=str(status), reason=reason, trials=len(results),
                             failed=sum(r.status != Status.SUCCESS for r in results))
                series.stop(status.recorded, reason, signal=self.interrupt.signal_name)
                self.state = RunState.DONE
        return SeriesResult(status, reason, self.out_dir, results, index_path, series_path,
                            signal=self.interrupt.signum)

    def _run_trials(self, series: Recorder, results: list[TrialResult], index_path: Path) -> tuple[Status, str]:
        for trial in self.plan.trials:
            self._check_interrupt()
            result = self.steps.run_trial(trial, results)
            write_index(index_path, [r.index_row(self.out_dir) for r in results])
            series.event("note", "trial_end", trial=trial.index, status=str(result.status), reason=result.reason,
                         file=str(result.path.name), needle_left=result.needle_left)
            self.progress.message(f"{trial.label}: {result.status}" + (f" — {result.reason}" if result.reason
                                                                       else ""))
            if result.status in (Status.SUCCESS, Status.NO_CONTACT):
                continue
            self._failed += 1
            if result.status == Status.ABORT:
                return Status.ABORT, result.reason
            if result.trip is None or not result.series_goes_on:
                why = f"; series stopped ({result.series_stop_why})" if result.series_stop_why else ""
                return Status.FAIL, f"trial {trial.index}: {result.reason}{why}"
        failed = [r.trial.index for r in results if r.status == Status.FAIL]
        if failed:
            return Status.FAIL, f"{len(failed)} trial(s) failed: {', '.join(map(str, failed))}"
        if any(r.status == Status.NO_CONTACT for r in results):
            return Status.NO_CONTACT, "no tissue contact in trial(s) " + ", ".join(
                str(r.trial.index) for r in results if r.status == Status.NO_CONTACT)
        return Status.SUCCESS, ""

    # ---------------------------------------------------------------- preflight
    def _preflight(self, series: Recorder) -> None:
        """Subscribe, check both streams are alive, the arm is ready and in the air, and zero once."""
        assert self.rig is not None
        robot, sensor = self.rig.robot, self.rig.sensor
        robot.subscribe(self._on_state)
        sensor.subscribe(self._on_wrench)
        deadline = monotonic_ns() + int(PREFLIGHT_TIMEOUT_S * 1e9)
        while self.fusion.state is None or self.fusion.force_count == 0:
            self._check_interrupt()
            if monotonic_ns() > deadline:
                which = "robot state" if self.fusion.state is None else "force samples"
                raise DeviceFault(f"preflight: no {which} within {PREFLIGHT_TIMEOUT_S:g} s — check the device is "
                                  "connected and streaming")
            self._tick.wait(LOOP_PERIOD_S)
        state = self.fusion.state
        assert state is not None
        if state.emergency_stopped or state.protective_stopped:
            raise DeviceFault(f"preflight: the robot is in safety mode {state.safety_mode} (protective or emergency "
                              "stop): clear it on the teach pendant first")
        pose = state.tcp_pose
        if not self.limits.workspace.contains((pose.x, pose.y, pose.z)):
            raise DeviceFault(f"preflight: the TCP ({pose.x:.3f}, {pose.y:.3f}, {pose.z:.3f}) m is outside the "
                              "protocol's workspace: jog the arm into it first")
        sites = self.plan.protocol.sites
        in_gel = [s.name for s in sites if tip_depth_mm(s, pose) > -1.0
                  and abs(pose.x - s.surface[0]) < 0.03 and abs(pose.y - s.surface[1]) < 0.03]
        if in_gel:
            raise DeviceFault(f"preflight: the needle tip is at or below the surface of site {in_gel[0]}: jog the arm "
                              "up first")
        self._plan_first_travel(pose, series)
        offset = zero_sensor(self.fusion, self.plan.protocol.zeroing.samples, self._poll)
        series.event("note", "preflight_ok", tcp=pose.as_list(), offset=list(offset.as_tuple()),
                     devices=self.devices)
        self.monitor.arm()

    def _plan_first_travel(self, pose: Pose, series: Recorder) -> None:
        """Plan the first travel from where the arm is (the last series may have left it anywhere), checked again."""
        planned, self.plan = self.plan, plan_from_pose(self.plan, pose, self.config)
        self._remaining_s = self.plan.duration_s
        first = self.plan.trials[0].phases if self.plan.trials else ()
        series.event("note", "first_travel", start=pose.as_list(),
                     phases=[{"name": p.name, "distance_mm": p.distance_mm, "duration_s": p.duration_s}
                             for p in first if p.name in ("lift", "travel")])
        require_plan_ok(self.plan, f"preflight: from the arm's pose ({pose.x:.3f}, {pose.y:.3f}, {pose.z:.3f}) m",
                        since=planned)

    # --------------------------------------------------------------- waiting
    def _poll(self) -> None:
        """One look at everything a waiting loop must react to: trips first, then signals; then the display."""
        self._check_trip()
        self._check_interrupt()
        self._show()

    def _wait(self, duration_s: float) -> None:
        deadline = monotonic_ns() + int(duration_s * 1e9)
        while monotonic_ns() < deadline:
            self._poll()
            self.monitor.tripped.wait(min(LOOP_PERIOD_S, max(0.0, (deadline - monotonic_ns()) / 1e9)))
        self._check_trip()

    def _move(self, phase: Phase, rec: Recorder, trial: Trial) -> None:
        self.steps.move(phase, rec, trial)

    def _check_trip(self) -> None:
        # A trip still being handled counts: its stop can end a move before "tripped" is set, and the arm at rest
        # short of its target would otherwise read as a device fault (seen under load for a protective stop).
        trip = self.monitor.settled_trip()
        if trip is not None:
            raise SafetyTrip(trip.message, monitor=trip.monitor, value=trip.value, limit=trip.limit)

    def _check_interrupt(self) -> None:
        if self.interrupt.requested:
            raise Interrupted()

    # -------------------------------------------------------------- display
    def _show(self) -> None:
        trial = self._trial
        if trial is None:
            return
        elapsed = monotonic_ns() / 1e9 - self._phase_t0
        phase_s = trial.phase(self._phase).duration_s if self._phase in {p.name for p in trial.phases} else 0.0
        self.progress.update(ProgressSnapshot(trial.index, len(self.plan.trials), trial.site.name, self._phase,
                                              self.fusion.depth_mm, self.fusion.force_n,
                                              self._remaining_s - min(elapsed, phase_s), self._failed))

    def _set_state(self, state: RunState, series: Recorder) -> None:
        self.state = state
        series.event("note", "state", state=str(state))

