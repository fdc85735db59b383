"""What runs on the devices' reader threads: the safety checks first, then the fusion of the two streams.

Robot states (125 or 500 Hz, RTDE thread) and wrench samples (100 Hz, FT300 thread) arrive separately.  Each one is
handed to the safety monitor *before* anything else (the stop must not wait for recording), then zeroed, fused with
the tip depth into the ``/needle`` topic, collected for zeroing and the insertion's metrics, and recorded.  The runner's
own thread only reads the newest values from here.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

import numpy as np

from pcnl_rig.experiment.safety import SafetyMonitor
from pcnl_rig.recording.recorder import Recorder
from pcnl_rig.records import RobotState, Wrench, WrenchSample
from pcnl_rig.timebase import monotonic_ns

#: Longest a robot state's depth is carried forward (or back) to a force sample's time (s): a little over two cycles
#: of a CB3 (8 ms), so that the carried depth is off by at most speed × 20 ms (0.4 mm at 20 mm/s) when the arm
#: changes speed in between, while ordinary jitter between the two streams leaves no stairs.
MAX_DEPTH_EXTRAPOLATION_S = 0.02
#: Longest a force sample ahead of the newest robot state by more than :data:`MAX_DEPTH_EXTRAPOLATION_S` waits for
#: a state at or after its own time before it is paired with a carried depth (s, its age on the host clock): the
#: robot stream has a hole (the controller skipped packages, or its reader was held off the CPU), and carried depths
#: would stand still across it and then jump.
MAX_PAIRING_WAIT_S = 0.5
#: Robot states kept to place a late force sample: ~0.5 s at 500 Hz (a force burst after a stall reaches that far).
DEPTH_HISTORY = 256
#: Longest the runner waits, after a move, for the force samples measured up to its end (s): they arrive late in a
#: burst when the sensor's reader was held off the CPU (once the last 85 ms of a stroke, 3.4 mm at 40 mm/s); a
#: stream that stays silent longer than this is the stale-force monitor's to report.
FORCE_CATCH_UP_S = 1.0
#: How often that wait looks at the safety monitor (s).
TRIP_POLL_S = 0.02


class StreamFusion:
    """The newest values of both streams, and the per-trial collections; fed from the reader threads.

    :param monitor: checks every sample before anything else is done with it.
    """

    def __init__(self, monitor: SafetyMonitor) -> None:
        self.monitor = monitor
        #: The trial's recorder (None between trials): set and cleared by the runner.
        self.recorder: Recorder | None = None
        self.offset = Wrench()
        #: Standard deviation of the axial force at the last zeroing (needle in air): the no-contact check's noise.
        self.noise_sd_n = math.nan
        self.depth_mm = math.nan
        self.velocity_mm_s = 0.0
        self.force_n = 0.0
        self.state: RobotState | None = None
        # The last ~0.5 s of (time, depth, velocity), oldest first: a force sample older than the newest state (the
        # two streams arrive in bursts on a busy host) takes the depth of its own time, not the newest.
        self._depths: deque[tuple[int, float, float]] = deque(maxlen=DEPTH_HISTORY)
        self._depths_lock = threading.Lock()
        self.force_count = 0
        #: Time of the newest force sample fused (host monotonic ns; −1 before the first).
        self.last_force_t_ns = -1
        self._force_arrived = threading.Condition()
        # Force samples (time, axial force) waiting for the robot state that places them, oldest first; pairing and
        # recording happen under the lock, in the samples' order, from whichever reader thread finds them ready.
        self._unpaired: deque[tuple[int, float]] = deque()
        self._pairing_lock = threading.Lock()
        self._zero_buffer: list[Wrench] | None = None
        self._zero_target = 0
        self.zero_done = threading.Event()
        self._insert: list[tuple[float, float]] | None = None
        #: Deepest tip depth of the robot states since :meth:`collect_insertion` (mm; −inf before any).
        self.insertion_deepest_mm = -math.inf

    # ------------------------------------------------------------ reader threads
    def on_state(self, state: RobotState) -> None:
        self.monitor.on_robot_state(state)  # safety first: the stop must not wait for recording
        self.state = state
        self.depth_mm = self.monitor.last_depth_mm
        self.velocity_mm_s = -1000.0 * float(state.tcp_speed[2])  # along the insertion axis (−z)
        with self._depths_lock:
            self._depths.append((state.t_mono_ns, self.depth_mm, self.velocity_mm_s))
        if self._insert is not None and self.depth_mm > self.insertion_deepest_mm:
            self.insertion_deepest_mm = self.depth_mm
        rec = self.recorder
        if rec is not None:
            rec.record_robot_state(state)
        if self._unpaired:
            with self._pairing_lock:
                self._pair_ready(state.t_mono_ns + int(MAX_DEPTH_EXTRAPOLATION_S * 1e9))

    def on_wrench(self, sample: WrenchSample) -> None:
        zeroed = sample.wrench - self.offset
        axial = -zeroed.fz  # sensor z = needle axis; resistance shows as negative fz
        self.monitor.on_force(axial, sample.t_mono_ns)
        self.force_n = axial
        self.force_count += 1
        buf = self._zero_buffer
        if buf is not None and len(buf) < self._zero_target:
            buf.append(sample.wrench)
            if len(buf) >= self._zero_target:
                self.zero_done.set()
        rec = self.recorder
        if rec is not None:
            rec.record_wrench(sample, zeroed)
        state = self.state
        with self._pairing_lock:
            self._unpaired.append((sample.t_mono_ns, axial))
            self._pair_ready(math.inf if state is None else state.t_mono_ns + int(MAX_DEPTH_EXTRAPOLATION_S * 1e9))

    def flush(self) -> None:
        """Pair every waiting force sample now, with the depth there is (before a trial's samples are taken)."""
        with self._pairing_lock:
            self._pair_ready(math.inf)

    def _pair_ready(self, placed_through_ns: float) -> None:
        """Pair the waiting samples the robot states place (up to ``placed_through_ns``), and those that waited too
        long; the rest wait, in order (call with the pairing lock held)."""
        now = monotonic_ns()
        while self._unpaired:
            t, axial = self._unpaired[0]
            if t > placed_through_ns and now - t < MAX_PAIRING_WAIT_S * 1e9:
                return
            self._unpaired.popleft()
            depth = self.depth_at(t)
            ins = self._insert
            if ins is not None:
                ins.append((depth, axial))
            rec = self.recorder
            if rec is not None:
                rec.record_needle(t, depth, self.velocity_mm_s, axial)
            with self._force_arrived:  # after the sample is collected and recorded: "arrived" means it is in place
                self.last_force_t_ns = max(self.last_force_t_ns, t)
                self._force_arrived.notify_all()

    def wait_for_force_through(self, t_mono_ns: int, timeout_s: float = FORCE_CATCH_UP_S) -> bool:
        """Wait (at most ``timeout_s``) until a force sample measured at or after ``t_mono_ns`` has been fused.

        The two streams arrive independently: when a move is reported done, the force samples of its last
        milliseconds may still be on their way (a sensor reader held off the CPU delivers them in a burst, stamped
        with their own times).  True when they are in; False after ``timeout_s``, or at once when the monitor has
        tripped (the trip is handled first).
        """
        deadline = time.monotonic() + timeout_s
        with self._force_arrived:
            while self.last_force_t_ns < t_mono_ns:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self.monitor.tripped.is_set():  # a trip is handled at once, not after this
                    return False
                self._force_arrived.wait(min(remaining, TRIP_POLL_S))
        return True

    def depth_at(self, t_mono_ns: int) -> float:
        """Tip depth at a force sample's time: between two robot states, interpolated; after the newest, its depth
        carried at its speed.

        Holding the last state's depth would put stairs into the depth–time record whenever one stream runs ahead of
        the other (a burst after a delay), and a model driven along that record would see the needle stop and jump.
        """
        state = self.state
        if state is None or math.isnan(self.depth_mm):
            return self.depth_mm
        t_ref, depth_ref, v_ref = state.t_mono_ns, self.depth_mm, self.velocity_mm_s
        if t_mono_ns < t_ref:
            with self._depths_lock:
                history = list(self._depths)
            newer: tuple[int, float, float] | None = None
            for t, depth, v in reversed(history):
                if t <= t_mono_ns:
                    if newer is None or newer[0] == t:
                        return depth
                    return depth + (t_mono_ns - t) / (newer[0] - t) * (newer[1] - depth)
                newer = (t, depth, v)
            if newer is not None:  # older than every state kept: carried back from the oldest
                t_ref, depth_ref, v_ref = newer
        dt_s = min(max((t_mono_ns - t_ref) / 1e9, -MAX_DEPTH_EXTRAPOLATION_S), MAX_DEPTH_EXTRAPOLATION_S)
        return depth_ref + v_ref * dt_s

    # ------------------------------------------------------------ collections
    def collect_raw(self, n: int) -> None:
        """Start collecting the next ``n`` raw wrenches (for zeroing); :attr:`zero_done` is set once they are in."""
        self.zero_done.clear()
        self._zero_target = n
        self._zero_buffer = []

    def take_raw(self) -> list[Wrench]:
        """Stop collecting and return what was collected."""
        buf, self._zero_buffer = self._zero_buffer or [], None
        return buf

    @property
    def raw_collected(self) -> int:
        return len(self._zero_buffer or [])

    def collect_insertion(self) -> None:
        """Start collecting (depth, axial force) pairs for the insertion's metrics, and its deepest state."""
        self.insertion_deepest_mm = -math.inf
        self._insert = []

    def take_insertion(self) -> np.ndarray:
        """Stop collecting; the pairs as an (n, 2) array (one NaN row when there were none)."""
        self.flush()
        pairs, self._insert = self._insert, None
        return np.array(pairs or [(math.nan, math.nan)], dtype=float)
