"""Offline recorder of simulated series: rig trials whose truth is known, stepped in simulated time.

``pcnl-rig sim serve`` runs the doubles in real time: a trial takes its full wall time (~10–40 s).  This module runs
the same trial with the same components, in simulated time, and writes the same MCAP file through the project's
:class:`~pcnl_rig.recording.recorder.Recorder`, so a benchmark can record hundreds of trials whose truth it knows:

- **the plan**: the runner's own (:func:`~pcnl_rig.experiment.plan.build_plan` on a protocol with the thesis'
  velocity-series settings: travel at the clearance height, approach to the 10 mm stand-off, settle, zero 100
  samples in air, insert at 2000 mm/s², dwell 0.5 s, retract at 50 mm/s / 500 mm/s²), and its ``run_start``
  (:class:`~pcnl_rig.experiment.run_metadata.RunMetadata`), ``run_stop`` fields, phases and commands;
- **the arm**: the UR double's motion profiles (:class:`~pcnl_rig.sim_doubles.ur.motion.LinearMove`) sampled at its
  control cycle (125 Hz as a CB3), started one cycle back as the double starts a segment, the runner's loop
  noticing the end within its 20 ms period;
- **the force**: the doubles' :class:`~pcnl_rig.sim_doubles.world.World` (one fresh gel volume under the site, its
  model stepper sub-stepping each control cycle at 2 ms), read by the FT300 at 100 Hz on its own clock through the
  FT300 double's :class:`~pcnl_rig.sim_doubles.ft300.sensor_model.SensorErrorModel` (bias, drift, noise; seeded) and
  its 0.01 N counts;
- **the host side**: the runner's :class:`~pcnl_rig.experiment.fusion.StreamFusion` (zeroing, depth registered to
  the surface, the ``/needle`` samples) behind an unarmed :class:`~pcnl_rig.experiment.safety.SafetyMonitor`, and
  the run summary's :func:`~pcnl_rig.experiment.metrics.insertion_metrics` and
  :func:`~pcnl_rig.experiment.contact_check.check_contact`.

What the file adds: one metadata record ``truth`` (:data:`TRUTH_RECORD`; :func:`read_truth` decodes it) with the
noise-free force at every ``/needle`` sample and at every model step, the model's punctures and the noise σ.  The
analysis reads ``run_start`` and ``run_stop`` only, never this record.  ``run_start`` says
``simulated_offline = true``.

What it leaves out: the doubles' real-time imperfections (descheduled threads, bursts, skipped cycles) and faults;
the stamp latencies are fixed (:data:`RTDE_DELAY_NS`, :data:`FT300_DELAY_NS`).  A series has an ``index.csv`` but no
``series.mcap``.
"""

from __future__ import annotations

import base64
import math
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from pcnl_rig.config import LimitsConfig, RigConfig, ToolConfig, rig_from_dict
from pcnl_rig.drivers.ft300.codec import counts_to_wrench, wrench_to_counts
from pcnl_rig.drivers.ur.kinematics import UR5_HOME_Q, UR5Kinematics, fast_rotvec
from pcnl_rig.errors import ConfigError
from pcnl_rig.experiment.after_trip import needle_left
from pcnl_rig.experiment.contact_check import check_contact
from pcnl_rig.experiment.fusion import StreamFusion
from pcnl_rig.experiment.index import write_index
from pcnl_rig.experiment.metrics import insertion_metrics
from pcnl_rig.experiment.plan import (
    FT300_RATE_HZ,
    NEEDLE_DOWN_ROTVEC,
    Phase,
    Plan,
    Trial,
    build_plan,
    site_pose,
    tip_depth_mm,
    trial_order,
)
from pcnl_rig.experiment.predict import PredictedCurve, predict_curve
from pcnl_rig.experiment.protocol import Protocol, protocol_from_dict
from pcnl_rig.experiment.results import TrialResult
from pcnl_rig.experiment.run_metadata import RunMetadata
from pcnl_rig.experiment.safety import SafetyLimits, SafetyMonitor
from pcnl_rig.experiment.status import Status
from pcnl_rig.model import ModelParams, preset
from pcnl_rig.model.tomlio import params_to_toml
from pcnl_rig.recording import topics
from pcnl_rig.recording.loader import Run, load_run
from pcnl_rig.recording.metadata import encode_metadata
from pcnl_rig.recording.recorder import Recorder
from pcnl_rig.records import Pose, RobotState, Wrench, WrenchSample, rotvec_to_matrix
from pcnl_rig.sim_doubles.ft300.sensor_model import SensorErrorModel, SensorErrors
from pcnl_rig.sim_doubles.ur.motion import LinearMove
from pcnl_rig.sim_doubles.world import BLOCK_ENTRY_RADIUS_M, GelScene, GelVolume, World

#: Name of the MCAP metadata record holding the truth (the analysis reads ``run_start`` / ``run_stop`` only).
TRUTH_RECORD = "truth"
TRUTH_FORMAT = "pcnl-rig offline truth 1"

# ----------------------------------------------------------------------------------------------- timing
# Latencies of the real-time rig, measured on the doubles' own recordings (12 trials of `pcnl-rig run` against
# `pcnl-rig sim serve`): a command reaches the arm 1–9 ms before its first moving state (the next control cycle),
# the runner starts the next phase 8–28 ms after the last moving state (one cycle for the control program to say
# "done", then the runner's 20 ms loop), the zeroing ends 0.2 ms after its 100th sample.
#: A state package is on the host this long after its control cycle (its stamp is the cycle's time).
RTDE_DELAY_NS = 500_000
#: A sensor frame is stamped this long after the FT300 sampled it.
FT300_DELAY_NS = 300_000
#: A move command reaches the control program's registers this long after the runner sent it.
COMMAND_DELAY_NS = 500_000
#: The runner's loop period while a move runs (its LOOP_PERIOD_S plus the loop's own work).
RUNNER_POLL_NS = 20_100_000
#: From opening a trial's recording to its first phase event; between a phase's end and the next phase's event.
OPEN_TO_FIRST_PHASE_NS = 1_950_000
PHASE_GAP_NS = 15_000
#: From a phase event to its move command (the insert records its prediction first).
PHASE_TO_COMMAND_NS = 12_000
INSERT_TO_COMMAND_NS = 160_000
#: The zeroing (and any wait for a sample) ends this long after the sample that completes it arrived.
SAMPLE_WAKE_NS = 200_000
#: The FT300 streams at 100 Hz.
SENSOR_PERIOD_NS = round(1e9 / FT300_RATE_HZ)
#: Controller uptime when the doubles started (the UR double's UPTIME_AT_START_S).
CONTROLLER_UPTIME_S = 1234.5


def devices(ur_frequency_hz: float = 125.0) -> dict[str, object]:
    """The recorded identity of the devices: the doubles' own (a CB3, or an e-Series at 500 Hz), offline addresses."""
    version = "5.11.0.108249" if ur_frequency_hz == 500.0 else "3.15.7.106331"
    return {
        "ft300": {"firmware": "FTS-3.0.4", "serial_number": "FTS-0042", "year": 2019, "address": "offline"},
        "robot": {"address": "offline", "controller_version": version,
                  "polyscope_version": f"URSoftware {version} (simulated)", "rtde_protocol": 2,
                  "rtde_frequency_hz": ur_frequency_hz, "register_base": 24, "watchdog_min_hz": 1.0},
    }


#: Robot modes of a running arm (RUNNING, NORMAL, PLAYING, power on + program running, normal safety).
_RUNNING = (7, 1, 2, 3, 1)
#: The control program's states (drivers/ur/control_program.py): ready, moving.
_READY, _MOVING = 1, 2


# ----------------------------------------------------------------------------------------------- truth sets
def _with_layers(base: ModelParams, name: str, layers: Sequence[Any]) -> ModelParams:
    return base.model_copy(update={"name": name, "tissue": base.tissue.model_copy(update={"layers": list(layers)})})


def _scaled_gel(name: str, stiffness_factor: float, puncture_force_n: float) -> ModelParams:
    """gel10 with both springs (surface and tip contact) scaled and another puncture threshold."""
    base = preset("gel10")
    layer = base.tissue.layers[0]
    return _with_layers(base, name, [layer.model_copy(update={
        "name": name, "stiffness": layer.stiffness * stiffness_factor,
        "contact_stiffness": layer.contact_stiffness * stiffness_factor, "puncture_force_n": puncture_force_n})])


def _two_layer() -> ModelParams:
    """30 mm of gel10 over a tougher layer: a second puncture (2.5 N) 30 mm down, more cutting and friction below."""
    base = preset("gel10")
    top = base.tissue.layers[0].model_copy(update={"name": "upper", "thickness_m": 0.03})
    deep = base.tissue.layers[0].model_copy(update={
        "name": "lower", "thickness_m": 0.17, "puncture_force_n": 2.5, "cutting_force_n": 1.0,
        "friction_static_pos_n_m": 40.0, "friction_static_neg_n_m": 40.0,
        "friction_coulomb_pos_n_m": 30.0, "friction_coulomb_neg_n_m": 30.0,
        "friction_viscous_pos_n_s_m2": 500.0, "friction_viscous_neg_n_s_m2": 500.0})
    return _with_layers(base, "two_layer", [top, deep])


def _truth_sets() -> dict[str, ModelParams]:
    thesis = preset("thesis")
    return {
        "gel10": preset("gel10"),
        "thesis": thesis,
        "stiff": _scaled_gel("stiff", 2.0, 2.5),
        "soft": _scaled_gel("soft", 0.5, 0.8),
        "two_layer": _two_layer(),
    }


#: The parameter sets of the truth benchmark, by name: the ``gel10`` and ``thesis`` presets, a stiffer and a softer
#: gel (gel10's springs ×2 with a 2.5 N puncture, ×0.5 with 0.8 N) and a two-layer tissue (``two_layer``).
TRUTH_SETS: Mapping[str, ModelParams] = _truth_sets()


def truth_params(params: ModelParams | str) -> ModelParams:
    """A parameter set given by itself, by a :data:`TRUTH_SETS` name, or by a preset name.

    :raises ConfigError: for an unknown name.
    """
    if isinstance(params, ModelParams):
        return params
    if params in TRUTH_SETS:
        return TRUTH_SETS[params]
    try:
        return preset(params)
    except ConfigError:
        raise ConfigError(f"unknown parameter set {params!r}; truth sets: {', '.join(TRUTH_SETS)}") from None


# ----------------------------------------------------------------------------------------------- the truth
@dataclass(frozen=True)
class PunctureTruth:
    """One puncture of the model: the layer, when (s since the run's start) and where (mm below the surface)."""

    layer: int
    t_s: float
    depth_mm: float
    #: The normal (contact) force at the puncture (N).
    force_n: float


@dataclass(frozen=True)
class TrialTruth:
    """What an offline trial really was.  Times are s since the run's start (the loader's ``t_s``)."""

    path: Path
    params_name: str
    speed_mm_s: float
    depth_mm: float
    seed: int
    status: str
    gel: bool
    #: σ of the sensor's Fz noise (N) the error model drew from.
    noise_sigma_n: float
    punctures: tuple[PunctureTruth, ...]
    #: Largest noise-free axial force of the insert phase at the model's steps, and its depth (mm).
    peak_force_n: float
    peak_depth_mm: float
    #: Largest noise-free axial force at the insert phase's ``/needle`` samples (what the sensor could see).
    sampled_peak_force_n: float
    #: The insert phase (s): from its event to the next phase's.
    insert_t_s: tuple[float, float]
    #: At every ``/needle`` sample, in the recorded order: its time, the noise-free contact force the sensor read,
    #: and the offset a noise-free sensor would have added after zeroing (bias + drift − the zero in use, N).
    needle_t_s: np.ndarray = field(repr=False)
    needle_force_n: np.ndarray = field(repr=False)
    needle_offset_n: np.ndarray = field(repr=False)
    #: At every model step (2 ms): time, tip depth (mm) and noise-free axial force (N).
    model_t_s: np.ndarray = field(repr=False)
    model_depth_mm: np.ndarray = field(repr=False)
    model_force_n: np.ndarray = field(repr=False)
    #: The parameter set as TOML (``pcnl_rig.model.tomlio``).
    params_toml: str = field(default="", repr=False)
    trial: int = 1
    repeat: int = 1
    duration_s: float = math.nan

    @property
    def puncture_depths_mm(self) -> tuple[float, ...]:
        return tuple(p.depth_mm for p in self.punctures)

    def params(self) -> ModelParams:
        """The parameter set the trial was simulated with."""
        import tomllib

        return ModelParams.model_validate(tomllib.loads(self.params_toml))

    def as_record(self) -> dict[str, object]:
        """The ``truth`` metadata record (scalars as JSON, arrays compressed)."""
        arrays = {k: _pack(getattr(self, k)) for k in _ARRAYS}
        return {
            "format": TRUTH_FORMAT, "params_name": self.params_name, "speed_mm_s": self.speed_mm_s,
            "depth_mm": self.depth_mm, "seed": self.seed, "status": self.status, "gel": self.gel,
            "noise_sigma_n": self.noise_sigma_n, "trial": self.trial, "repeat": self.repeat,
            "duration_s": self.duration_s,
            "punctures": [{"layer": p.layer, "t_s": p.t_s, "depth_mm": p.depth_mm, "force_n": p.force_n}
                          for p in self.punctures],
            "peak_force_n": self.peak_force_n, "peak_depth_mm": self.peak_depth_mm,
            "sampled_peak_force_n": self.sampled_peak_force_n, "insert_t_s": list(self.insert_t_s),
            "arrays": arrays, "params_toml": self.params_toml,
        }


_ARRAYS = ("needle_t_s", "needle_force_n", "needle_offset_n", "model_t_s", "model_depth_mm", "model_force_n")


def _pack(a: np.ndarray) -> str:
    return base64.b64encode(zlib.compress(np.asarray(a, dtype="<f8").tobytes(), 6)).decode("ascii")


def _unpack(s: str) -> np.ndarray:
    return np.frombuffer(zlib.decompress(base64.b64decode(s)), dtype="<f8").copy()


def _num(v: object) -> float:
    return float(v) if isinstance(v, int | float) else math.nan


def read_truth(run: Run | str | Path) -> TrialTruth:
    """The truth of an offline trial, from its recording (or a loaded run).

    :raises ConfigError: the recording has no truth record (it was not made by this module).
    """
    loaded = run if isinstance(run, Run) else load_run(run)
    rec = loaded.metadata.get(TRUTH_RECORD)
    if not rec or rec.get("format") != TRUTH_FORMAT:
        raise ConfigError(f"{loaded.path}: no '{TRUTH_RECORD}' record of an offline trial")
    arrays = rec["arrays"]
    insert = rec.get("insert_t_s") or [math.nan, math.nan]
    return TrialTruth(
        path=Path(loaded.path) if loaded.path is not None else Path(),
        params_name=str(rec["params_name"]), speed_mm_s=_num(rec["speed_mm_s"]), depth_mm=_num(rec["depth_mm"]),
        seed=int(rec["seed"]), status=str(rec["status"]), gel=bool(rec["gel"]),
        noise_sigma_n=_num(rec["noise_sigma_n"]),
        punctures=tuple(PunctureTruth(int(p["layer"]), _num(p["t_s"]), _num(p["depth_mm"]), _num(p["force_n"]))
                        for p in rec["punctures"]),
        peak_force_n=_num(rec["peak_force_n"]), peak_depth_mm=_num(rec["peak_depth_mm"]),
        sampled_peak_force_n=_num(rec["sampled_peak_force_n"]),
        insert_t_s=(_num(insert[0]), _num(insert[1])),
        params_toml=str(rec.get("params_toml", "")), trial=int(rec.get("trial", 1)),
        repeat=int(rec.get("repeat", 1)), duration_s=_num(rec.get("duration_s")),
        **{k: _unpack(arrays[k]) for k in _ARRAYS},
    )


# ----------------------------------------------------------------------------------------------- protocols
#: The approach, zeroing, insertion, retraction and limits of ``protocols/thesis-velocity-series.toml``.
_TEMPLATE: dict[str, Any] = {
    "protocol": {"name": "offline-series", "description": "offline simulated series (pcnl_rig.sim_doubles."
                                                          "offline_series): the truth is in each file"},
    "metadata": {"require_operator": False, "require_notes": False},
    "gel": {"concentration_pct": 10.0, "bloom": 250, "temperature_c": 4.0, "cure_time_h": 24.0,
            "batch": "offline", "recipe": "simulated"},
    "needle": {"type": "Boston Scientific percutaneous access needle", "gauge": 18, "length_mm": 200.0},
    "approach": {"clearance_mm": 40.0, "standoff_mm": 10.0, "speed_mm_s": 80.0, "acceleration_mm_s2": 800.0,
                 "settle_s": 0.5},
    "zeroing": {"samples": 100},
    "insertion": {"speed_mm_s": 20.0, "depth_mm": 20.0, "acceleration_mm_s2": 2000.0, "dwell_s": 0.5},
    "retraction": {"speed_mm_s": 50.0, "acceleration_mm_s2": 500.0},
    "limits": {"max_force_n": 50.0, "max_depth_mm": 155.0,
               "workspace": {"x": [0.15, 0.65], "y": [-0.35, 0.35], "z": [-0.10, 0.40]}},
    "after_trip": {"insert": "retract", "dwell": "retract", "retract": "retract"},
    "series": {"speeds_mm_s": [20.0], "depths_mm": [20.0], "repeats": 1, "on_trip": "continue",
               "order": "speed_first"},
}
#: Entry sites: a grid on one gel block's surface (z = 0.10 m), 35 mm apart (fresh gel: ≥ 15 mm).
SITE_GRID_X = tuple(round(0.22 + 0.035 * i, 4) for i in range(11))
SITE_GRID_Y = tuple(round(-0.28 + 0.035 * j, 4) for j in range(17))
SURFACE_Z_M = 0.10


def _sites(n: int) -> list[dict[str, Any]]:
    grid = [(x, y) for x in SITE_GRID_X for y in SITE_GRID_Y]
    if n > len(grid):
        raise ConfigError(f"an offline series has at most {len(grid)} trials (one fresh site each); got {n}")
    return [{"name": f"S{i + 1}", "surface": [x, y, SURFACE_Z_M], "volume": "block"}
            for i, (x, y) in enumerate(grid[:n])]


def series_protocol(speeds_mm_s: Sequence[float], depths_mm: Sequence[float], repeats: int = 1, *,
                    name: str = "offline-series", order: str = "speed_first",
                    overrides: Mapping[str, Mapping[str, Any]] | None = None) -> tuple[Protocol, bytes]:
    """A protocol for the series (the thesis' velocity-series settings, one fresh site per trial) and its TOML.

    :param overrides: per section, keys replacing the template's (e.g. ``{"approach": {"standoff_mm": 5.0}}``).
    """
    data: dict[str, Any] = {k: (dict(v) if isinstance(v, dict) else v) for k, v in _TEMPLATE.items()}
    for section, values in (overrides or {}).items():
        data[section] = {**data.get(section, {}), **values}
    data["protocol"] = {**data["protocol"], "name": name}
    n = len(speeds_mm_s) * len(depths_mm) * repeats
    data["series"] = {**data["series"], "speeds_mm_s": [float(v) for v in speeds_mm_s],
                      "depths_mm": [float(d) for d in depths_mm], "repeats": repeats, "order": order}
    data["limits"] = {**data["limits"], "max_depth_mm": max(float(data["limits"]["max_depth_mm"]),
                                                            max(depths_mm) + 5.0)}
    data["sites"] = _sites(n)
    text = _toml(data).encode("utf-8")
    return protocol_from_dict(data, f"<offline protocol {name}>"), text


def _toml(data: Mapping[str, Any]) -> str:
    """A protocol mapping as the TOML text a protocol file holds (recorded with the trial, as the runner records it)."""
    return "# generated by pcnl_rig.sim_doubles.offline_series\n" + tomli_w.dumps(dict(data))


def offline_rig(ur_frequency_hz: float = 125.0, tool: ToolConfig | None = None) -> RigConfig:
    """The rig file of the offline doubles: the simulated rig's tool and limits (2 s stream silence allowed)."""
    return rig_from_dict({
        "name": "simulated-rig-offline",
        "robot": {"host": "127.0.0.1", "rtde_frequency_hz": ur_frequency_hz, "watchdog_min_hz": 1.0},
        "ft300": {"transport": "serial", "port": "offline"},
        "tool": (tool or ToolConfig()).model_dump(),
        "limits": LimitsConfig(force_stale_s=2.0, robot_stale_s=2.0).model_dump(),
    }, source="<offline rig>")


# ----------------------------------------------------------------------------------------------- the recorder
class _OfflineRecorder(Recorder):
    """The project's Recorder, with a log of the ``/needle`` samples it was given and one extra metadata record.

    The extra record goes through the writer thread's queue like ``run_stop`` does (``Recorder`` has no public call
    for a metadata record of another name).
    """

    def __init__(self, path: Path, **kw: Any) -> None:
        super().__init__(path, **kw)
        self.needle_log: list[tuple[int, float, float, float]] = []

    def record_needle(self, t_mono_ns: int, depth_mm: float, velocity_mm_s: float, axial_force_n: float) -> None:
        self.needle_log.append((t_mono_ns, depth_mm, velocity_mm_s, axial_force_n))
        super().record_needle(t_mono_ns, depth_mm, velocity_mm_s, axial_force_n)

    def metadata_record(self, name: str, values: Mapping[str, object]) -> None:
        """Write a metadata record ``name`` (any JSON-able values) after everything queued before it."""
        self._put((self._w_metadata, name, encode_metadata(values), topics.RUN_STOP), None)

    def _w_metadata(self, name: str, record: dict[str, str], _topic: str) -> None:
        self._writer.write_metadata(name, record)


# ----------------------------------------------------------------------------------------------- the simulation
class _ModelTap:
    """Every step of a volume's model stepper (time, depth, axial force) and its punctures, as they happen.

    The stepper's axial part notes each puncture (layer, fraction of the step, depth, normal force) in its
    ``events`` list and the stepper clears it after every step; the tap keeps a copy of each note.
    """

    def __init__(self, stepper: Any) -> None:
        self.steps: list[tuple[float, float, float]] = []
        self.punctures: list[tuple[int, float, float, float]] = []
        self._notes: list[tuple[int, float, float, float]] = []
        self._stepper = stepper
        self._step = stepper.step
        self._first = True
        axial = getattr(stepper, "_axial", None)
        self._exact = isinstance(getattr(axial, "events", None), list)
        if self._exact:
            notes = self._notes

            class _Events(list[tuple[int, float, float, float]]):
                def append(self, item: tuple[int, float, float, float]) -> None:
                    notes.append(item)
                    super().append(item)

            axial.events = _Events()  # type: ignore[union-attr]
        stepper.step = self.step

    def step(self, t_s: float, depth_m: float, velocity_m_s: float) -> Any:
        before = self._stepper.last
        prev_t = t_s - self._stepper.dt_s if self._first else before.t_s
        n = len(self._notes)
        out = self._step(t_s, depth_m, velocity_m_s)
        if t_s <= prev_t and not self._first:
            return out  # a repeated time: the stepper answered with its last output
        self._first = False
        self.steps.append((t_s, depth_m, float(out.axial_force_n)))
        if self._exact:
            for layer, frac, depth, force in self._notes[n:]:
                self.punctures.append((int(layer), prev_t + frac * (t_s - prev_t), float(depth), float(force)))
        else:  # the transition only: the step's end
            for i, (was, now) in enumerate(zip(before.punctured_layers, out.punctured_layers, strict=False)):
                if now and not was:
                    self.punctures.append((i, t_s, depth_m, float(out.normal_force_n)))
        return out


@dataclass
class _Move:
    target: Pose
    speed_m_s: float
    accel_m_s2: float
    pickup_ns: int


class _OfflineRig:
    """The arm, the sensor and the world stepped in simulated host time, feeding the runner's stream fusion.

    Events in time order: the arm's control cycles (the world is stepped to each cycle's time, the state goes to the
    host :data:`RTDE_DELAY_NS` later), the sensor's 100 Hz samples (read from the world at their time, the newest
    cycle's contact, as the FT300 double reads a world stepped in real time; stamped :data:`FT300_DELAY_NS` later).
    """

    def __init__(self, *, world: World, fusion: StreamFusion, sensor: SensorErrorModel, sensor_zero_ns: int,
                 start: Pose, t0_ns: int, rng: np.random.Generator, ur_frequency_hz: float, tool: ToolConfig,
                 sensor_age_s: float) -> None:
        self.world, self.fusion, self.sensor = world, fusion, sensor
        #: Host time of the sensor clock's 0 (the error model runs on a clock of its own, so that a seed gives the
        #: same readings whenever the trial is recorded).
        self.sensor_zero_ns = sensor_zero_ns
        self.period_ns = round(1e9 / ur_frequency_hz)
        self.kin = UR5Kinematics(tuple(tool.tcp_offset))
        self.pos = np.array([start.x, start.y, start.z], dtype=float)
        self.rot = rotvec_to_matrix(np.asarray(start.rotvec, dtype=float))
        self.rotvec = tuple(float(v) for v in fast_rotvec(self.rot))
        self.speed = np.zeros(6)
        self.q = tuple(float(v) for v in self.kin.inverse(start, UR5_HOME_Q))
        self.qd: tuple[float, ...] = (0.0,) * 6
        self.segment: LinearMove | None = None
        self.seg_t0_ns = 0
        self._q_from = self.q
        self._q_to = self.q
        self.move: _Move | None = None
        self.seq = 0
        self.done_seq = 0
        self.done_ns: int | None = None  # cycle at which the last segment ended
        self.next_cycle_ns = t0_ns + int(rng.integers(0, self.period_ns))
        self.next_tick_ns = t0_ns + int(rng.integers(0, SENSOR_PERIOD_NS))
        self._uptime_ns = int((CONTROLLER_UPTIME_S + sensor_age_s) * 1e9) - t0_ns
        self.now_ns = t0_ns
        self._deliveries: list[tuple[int, int, RobotState | WrenchSample]] = []
        self._n = 0
        #: Per sensor sample (by its stamp): the noise-free contact force, the offset a noise-free sensor adds.
        self.sample_truth: dict[int, tuple[float, float]] = {}
        self._true_fz_offset: dict[int, float] = {}

    # -- commands -----------------------------------------------------------------------------------------------
    def start_move(self, target: Pose, speed_m_s: float, accel_m_s2: float, sent_ns: int, extra_ns: int = 0) -> None:
        self.seq += 1
        self.move = _Move(target, speed_m_s, accel_m_s2, sent_ns + COMMAND_DELAY_NS + extra_ns)
        self.done_ns = None

    def motion_done_seen_ns(self) -> int | None:
        """When the host sees the move done: the control program says so one cycle after the segment ended."""
        if self.done_ns is None:
            return None
        return self.done_ns + self.period_ns + RTDE_DELAY_NS

    # -- the event loop -----------------------------------------------------------------------------------------
    def _next_event(self) -> int:
        nxt = min(self.next_cycle_ns, self.next_tick_ns)
        return min(nxt, self._deliveries[0][0]) if self._deliveries else nxt

    def _one(self) -> int:
        """Process the earliest event; its time."""
        t = self._next_event()
        if self._deliveries and self._deliveries[0][0] == t:
            _, _, item = self._deliveries.pop(0)
            if isinstance(item, RobotState):
                self.fusion.on_state(item)
            else:
                self._deliver_sample(item)
        elif t == self.next_cycle_ns:
            self._cycle(t)
            self.next_cycle_ns += self.period_ns
        else:
            self._tick(t)
            self.next_tick_ns += SENSOR_PERIOD_NS
        self.now_ns = max(self.now_ns, t)
        return t

    def _deliver(self, t_ns: int, item: RobotState | WrenchSample) -> None:
        self._n += 1
        entry = (t_ns, self._n, item)
        i = len(self._deliveries)
        while i > 0 and self._deliveries[i - 1][:2] > entry[:2]:
            i -= 1
        self._deliveries.insert(i, entry)

    def run_until(self, t_ns: int) -> None:
        """Everything that happens up to and including ``t_ns``."""
        while self._next_event() <= t_ns:
            self._one()
        self.now_ns = max(self.now_ns, t_ns)

    def run_until_true(self, cond: Callable[[], bool], limit_ns: int) -> int:
        """Events until ``cond()`` holds; the time of the event that made it hold (``limit_ns`` if none did)."""
        while not cond():
            if self._next_event() > limit_ns:
                self.run_until(limit_ns)
                return limit_ns
            t = self._one()
            if cond():
                return t
        return self.now_ns

    # -- the arm ------------------------------------------------------------------------------------------------
    def _cycle(self, t_ns: int) -> None:
        move = self.move
        if move is not None and move.pickup_ns <= t_ns:
            # The control program starts the segment from the last state, one cycle back (as SimArm._start does):
            # the first state of the move is one cycle into it.
            self.move = None
            target = np.array([move.target.x, move.target.y, move.target.z])
            rot1 = rotvec_to_matrix(np.asarray(move.target.rotvec, dtype=float))
            self.segment = LinearMove(self.pos.copy(), self.rot.copy(), target, rot1, move.accel_m_s2,
                                      move.speed_m_s, self.speed.copy())
            self.seg_t0_ns = t_ns - self.period_ns
            self._q_from = self.q
            self._q_to = tuple(float(v) for v in self.kin.inverse(move.target, self.q))
        seg = self.segment
        prev_q = self.q
        program_state = _READY
        if seg is not None:
            s = seg.sample((t_ns - self.seg_t0_ns) / 1e9)
            self.pos, self.rot, self.speed = s.position, s.rotation, s.speed
            # The joints follow the path's fraction (the arm's own IK per cycle costs more than the whole world).
            frac = float(np.linalg.norm(s.position - seg.p0)) / seg.length if seg.linear and seg.length > 0 else 1.0
            self.q = tuple(a + (b - a) * frac for a, b in zip(self._q_from, self._q_to, strict=True))
            program_state = _MOVING
            if s.done:
                self.segment = None
                self.speed = np.zeros(6)
                self.done_ns = t_ns
        else:
            self.speed = np.zeros(6)
            if self.done_ns is not None:
                self.done_seq = self.seq
        dt = self.period_ns / 1e9
        self.qd = tuple((a - b) / dt for a, b in zip(self.q, prev_q, strict=True)) if seg is not None else (0.0,) * 6
        pose = Pose(float(self.pos[0]), float(self.pos[1]), float(self.pos[2]), *self.rotvec)
        speed = tuple(float(v) for v in self.speed)
        self.world.set_tcp(t_ns, pose, speed)
        robot_mode, safety_mode, runtime, robot_bits, safety_bits = _RUNNING
        state = RobotState(t_ns, (t_ns + self._uptime_ns) / 1e9, pose, speed, self.q, self.qd, robot_mode,
                           safety_mode, runtime, robot_bits, safety_bits, program_state,
                           {"ack_seq": self.seq, "done_seq": self.done_seq, "seq_readback": self.seq})
        self._deliver(t_ns + RTDE_DELAY_NS, state)

    # -- the sensor ---------------------------------------------------------------------------------------------
    def _tick(self, t_ns: int) -> None:
        true = self.world.wrench_at(t_ns)
        contact = self.world.contact.axial_force_n
        ts = t_ns - self.sensor_zero_ns
        reading = counts_to_wrench(wrench_to_counts(self.sensor.apply(true, ts)))
        stamp = t_ns + FT300_DELAY_NS
        # What reaches fz besides the contact and the noise: the payload's weight, the bias and the drift.
        self._true_fz_offset[stamp] = float(true.fz + contact + self.sensor.offset_at(ts)[2])
        self.sample_truth[stamp] = (float(contact), math.nan)
        self._deliver(stamp, WrenchSample(stamp, reading))

    def _deliver_sample(self, sample: WrenchSample) -> None:
        stamp = sample.t_mono_ns
        contact, _ = self.sample_truth[stamp]
        # axial = −(fz − zero): a noise-free sensor would add −(weight + bias + drift) + the zero's fz.
        self.sample_truth[stamp] = (contact, float(self.fusion.offset.fz - self._true_fz_offset.pop(stamp)))
        self.fusion.on_wrench(sample)


# ----------------------------------------------------------------------------------------------- one trial
def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), 31]))


def _sensor_seed(seed: int) -> int:
    return int(np.random.SeedSequence([int(seed), 7]).generate_state(1)[0])


def _prediction(params: ModelParams, protocol: Protocol, speed: float, depth: float,
                cache: dict[tuple[float, float], PredictedCurve]) -> PredictedCurve:
    key = (speed, depth)
    if key not in cache:
        cache[key] = predict_curve(params, speed, depth, accel_mm_s2=protocol.insertion.acceleration_mm_s2,
                                   standoff_mm=protocol.approach.standoff_mm)
    return cache[key]


@dataclass
class _Session:
    """What carries over from one trial to the next on one rig: the sensor's age and the zero in use."""

    sensor_age_s: float = 10.0
    offset: Wrench | None = None
    predictions: dict[tuple[float, float], PredictedCurve] = field(default_factory=dict)


def _zero(rig: _OfflineRig, n: int, limit_ns: int) -> tuple[Wrench, int]:
    """The runner's zeroing (experiment/zeroing.py) on the offline streams: the mean of the next ``n`` raw samples."""
    fusion = rig.fusion
    fusion.collect_raw(n)
    t = rig.run_until_true(fusion.zero_done.is_set, limit_ns)
    raw = fusion.take_raw()
    buf = np.array([w.as_tuple() for w in raw[:n]], dtype=float)
    offset = Wrench.from_seq(buf.mean(axis=0))
    fusion.offset = offset
    fusion.noise_sd_n = float(np.std(buf[:, 2]))
    return offset, t + SAMPLE_WAKE_NS


def _force_through(fusion: StreamFusion, t_ns: int) -> Callable[[], bool]:
    """Has a force sample measured at or after ``t_ns`` been fused (the runner's wait for a stroke's last forces)?"""
    return lambda: fusion.last_force_t_ns >= t_ns


def _preflight_zero(sensor: SensorErrorModel, world: World, start: Pose, n: int) -> Wrench:
    """The zero the runner takes before the first trial (preflight, the arm at rest in air at ``start``): the mean
    of ``n`` raw samples ending just before the trial (sensor time 0)."""
    world.set_tcp(0, start, (0.0,) * 6)
    gravity = world.wrench_at(0)  # the payload's weight only: no gel at the start pose
    raw = [counts_to_wrench(wrench_to_counts(sensor.apply(gravity, -(n - k) * SENSOR_PERIOD_NS - 2_000_000)))
           for k in range(n)]
    return Wrench.from_seq(np.array([w.as_tuple() for w in raw], dtype=float).mean(axis=0))


def _simulate_trial(path: Path, trial: Trial, plan: Plan, meta: RunMetadata, params: ModelParams, *, seed: int,
                    gel: bool, start: Pose, session: _Session, ur_frequency_hz: float,
                    sensor_errors: SensorErrors, noise: bool) -> tuple[TrialTruth, TrialResult]:
    protocol, config = plan.protocol, meta.config
    site = trial.site
    x, y, z = site.surface
    scene = GelScene((GelVolume(site.name, (x, y, z), radius_m=BLOCK_ENTRY_RADIUS_M),)) if gel else GelScene(())
    world = World(scene, params, config.tool)
    taps = [_ModelTap(stepper) for stepper in world._steppers.values()]
    limits = SafetyLimits(max_force_n=protocol.limits.max_force_n, max_depth_mm=protocol.limits.max_depth_mm,
                          force_stale_s=config.limits.force_stale_s, robot_stale_s=config.limits.robot_stale_s,
                          workspace=protocol.limits.workspace or config.limits.workspace)
    monitor = SafetyMonitor(limits, lambda: None, lambda s: tip_depth_mm(site, s.tcp_pose))  # never armed
    fusion = StreamFusion(monitor)
    curve = _prediction(params, protocol, trial.speed_mm_s, trial.depth_mm, session.predictions)
    result = TrialResult(trial, Status.FAIL, "the trial did not finish", path)
    # The sensor's clock: 0 at the trial's first phase, the sensor streaming since ``sensor_age_s`` before.
    sensor = SensorErrorModel(sensor_errors, seed=_sensor_seed(seed), noise=noise,
                              t0_ns=-int(session.sensor_age_s * 1e9))
    offset = session.offset if session.offset is not None else \
        _preflight_zero(sensor, World(GelScene(()), params, config.tool), start, protocol.zeroing.samples)
    rec = _OfflineRecorder(path, run_start=meta.trial_start(trial, offset, devices(ur_frequency_hz)),
                           attachments=meta.attachments(), log_level=None)
    try:
        base_ns = rec.clock.mono_anchor_ns  # the trial's time base: its recording's clock anchor
        t = base_ns + OPEN_TO_FIRST_PHASE_NS
        rig = _OfflineRig(world=world, fusion=fusion, sensor=sensor, sensor_zero_ns=t, start=start,
                          t0_ns=base_ns - 2 * SENSOR_PERIOD_NS, rng=_rng(seed), ur_frequency_hz=ur_frequency_hz,
                          tool=config.tool, sensor_age_s=session.sensor_age_s)
        fusion.offset = offset
        rig.run_until(base_ns)
        fusion.recorder = rec  # the runner hands the fusion its recorder as soon as the file is open
        phase_t: list[tuple[str, int]] = []
        first_move = True
        for phase in trial.phases:
            rig.run_until(t)
            fields: dict[str, Any] = {"duration_s": phase.duration_s, "end_depth_mm": phase.end_depth_mm}
            if phase.target is not None:
                fields.update(target=phase.target.as_list(), speed_mm_s=phase.speed_mm_s,
                              accel_mm_s2=phase.accel_mm_s2)
            rec.event("phase", phase.name, trial=trial.index, t_mono_ns=t, **fields)
            phase_t.append((phase.name, t))
            if phase.name == "zero":
                result.offset, t = _zero(rig, protocol.zeroing.samples,
                                         t + int(3 * phase.duration_s * 1e9) + 2_000_000_000)
                rec.event("note", "zero_offset", trial=trial.index, t_mono_ns=t,
                          offset=list(result.offset.as_tuple()))
            elif phase.name == "insert":
                t_pred = t + 15_000  # the model's curve on /model/prediction, its time zero at the insertion's start
                for i in range(curve.t_s.size):  # at the model's step, as trial_steps records it
                    rec.record_prediction(t_pred + int(float(curve.t_s[i]) * 1e9),
                                          depth_mm=float(curve.depth_mm[i]),
                                          axial_force_n=float(curve.axial_force_n[i]))
                fusion.collect_insertion()
                t = _move(rig, rec, trial, phase, t + INSERT_TO_COMMAND_NS, first=first_move)
                first_move = False
                # The stroke's last forces: a sample measured at or after the newest state's time is fused.
                end_state = fusion.state
                if end_state is not None and fusion.last_force_t_ns < end_state.t_mono_ns:
                    t = rig.run_until_true(_force_through(fusion, end_state.t_mono_ns),
                                           t + 1_000_000_000) + SAMPLE_WAKE_NS
                deepest = fusion.insertion_deepest_mm
                samples = fusion.take_insertion()
                result.insertion = samples
                result.metrics = insertion_metrics(samples[:, 0], samples[:, 1], trial.depth_mm, deepest,
                                                   curve.at_depths(samples[:, 0]))
            elif phase.target is not None:
                t = _move(rig, rec, trial, phase, t + PHASE_TO_COMMAND_NS, first=first_move)
                first_move = False
            else:
                t = t + int(phase.duration_s * 1e9) + 100_000
            t += PHASE_GAP_NS
        rig.run_until(t)
        # The run summary and the no-contact check, as the runner's _phases and _end.
        taken = result.insertion
        why = ""
        if taken is not None:
            result.contact = check_contact(taken[:, 0], taken[:, 1], noise_sd_n=fusion.noise_sd_n,
                                           zero_samples=protocol.zeroing.samples, predicted=curve)
            why = result.contact.reason() if result.contact.no_contact else ""
        status = Status.NO_CONTACT if why else Status.SUCCESS
        depth = fusion.depth_mm
        result.status, result.reason, result.retracted = status, why, True
        result.end_depth_mm, result.needle_left = depth, needle_left(depth)
        result.start_wall_ns = rec.clock.to_wall_ns(base_ns)
        result.duration_s = (t - base_ns) / 1e9
        rec.stop(status.recorded, why, trial_status=str(status), retracted=True, needle_left=result.needle_left,
                 end_depth_mm=depth, signal="", stop_wall_ns=rec.clock.to_wall_ns(t), duration_s=result.duration_s,
                 **result.metrics.as_fields())
        fusion.flush()
        fusion.recorder = None
        names = [n for n, _ in phase_t]
        ins = names.index("insert") if "insert" in names else -1
        span = ((phase_t[ins][1] - base_ns) / 1e9 if ins >= 0 else math.nan,
                (phase_t[ins + 1][1] - base_ns) / 1e9 if 0 <= ins < len(phase_t) - 1 else math.inf)
        truth = _truth(path, trial, params, seed, status, gel, sensor_errors, noise, taps, rig, rec, base_ns, span,
                       result.duration_s)
        rec.metadata_record(TRUTH_RECORD, truth.as_record())
    except BaseException as err:
        rec.stop("fail", f"{type(err).__name__}: {err}")
        rec.close()
        raise
    rec.close()
    session.offset = fusion.offset
    session.sensor_age_s += result.duration_s
    return truth, result


def _move(rig: _OfflineRig, rec: Recorder, trial: Trial, phase: Phase, t_ns: int, *, first: bool) -> int:
    """The runner's move: the command, the arm until the host sees it done, the runner's loop noticing."""
    assert phase.target is not None
    rec.event("command", "move_linear", trial=trial.index, t_mono_ns=t_ns, phase=phase.name,
              target=phase.target.as_list(), speed_mm_s=phase.speed_mm_s, accel_mm_s2=phase.accel_mm_s2)
    # The first move of a trial reached the arm a cycle later on the real-time doubles (8–16 ms, not 1–9 ms).
    rig.start_move(phase.target, phase.speed_mm_s / 1000.0, phase.accel_mm_s2 / 1000.0, t_ns,
                   rig.period_ns if first else 0)
    limit = t_ns + int((phase.duration_s * 1.5 + 3.0) * 1e9)
    poll = t_ns
    while True:
        poll += RUNNER_POLL_NS
        rig.run_until(poll)
        seen = rig.motion_done_seen_ns()
        if seen is not None and seen <= poll:
            return poll
        if poll > limit:
            raise RuntimeError(f"offline {trial.label}: {phase.name} did not finish (a bug of the offline recorder)")


def _truth(path: Path, trial: Trial, params: ModelParams, seed: int, status: Status, gel: bool,
           errors: SensorErrors, noise: bool, taps: list[_ModelTap], rig: _OfflineRig, rec: _OfflineRecorder,
           base_ns: int, insert_span: tuple[float, float], duration_s: float) -> TrialTruth:
    def since(ns: float) -> float:
        return (ns - base_ns) / 1e9

    log = rec.needle_log
    needle_t = np.array([since(t) for t, *_ in log])
    contact = np.array([rig.sample_truth.get(t, (math.nan, math.nan))[0] for t, *_ in log])
    offset = np.array([rig.sample_truth.get(t, (math.nan, math.nan))[1] for t, *_ in log])
    steps = [s for tap in taps for s in tap.steps]
    model_t = np.array([since(s[0] * 1e9) for s in steps])
    model_depth = np.array([s[1] * 1e3 for s in steps])
    model_force = np.array([s[2] for s in steps])
    punctures = tuple(PunctureTruth(layer, since(t * 1e9), depth * 1e3, force)
                      for tap in taps for layer, t, depth, force in tap.punctures)
    lo, hi = insert_span
    ins = (model_t >= lo) & (model_t < hi)
    if ins.any():
        k = int(np.flatnonzero(ins)[np.argmax(model_force[ins])])
        peak, peak_depth = float(model_force[k]), float(model_depth[k])
    else:
        peak, peak_depth = 0.0, math.nan
    ins_s = (needle_t >= lo) & (needle_t < hi)
    sampled_peak = float(np.max(contact[ins_s])) if ins_s.any() else math.nan
    return TrialTruth(
        path=path, params_name=params.name, speed_mm_s=trial.speed_mm_s, depth_mm=trial.depth_mm, seed=seed,
        status=str(status), gel=gel, noise_sigma_n=float(errors.noise_std.fz) if noise else 0.0,
        punctures=punctures, peak_force_n=peak, peak_depth_mm=peak_depth, sampled_peak_force_n=sampled_peak,
        insert_t_s=insert_span, needle_t_s=needle_t, needle_force_n=contact, needle_offset_n=offset,
        model_t_s=model_t, model_depth_mm=model_depth, model_force_n=model_force,
        params_toml=params_to_toml(params), trial=trial.index, repeat=trial.repeat, duration_s=duration_s,
    )


# ----------------------------------------------------------------------------------------------- public API
def _prepare(params: ModelParams | str, protocol: Protocol, protocol_bytes: bytes, out_dir: Path,
             ur_frequency_hz: float, start: Pose | None,
             session: _Session) -> tuple[ModelParams, Plan, RunMetadata, Pose]:
    p = truth_params(params)
    rig = offline_rig(ur_frequency_hz)
    first = protocol.sites[0]
    travel_z = max(s.surface[2] for s in protocol.sites) + protocol.approach.clearance_mm / 1000.0
    if start is None:
        # Above a site 60 mm before the first (where the last trial of a day would have left the arm).
        x, y, _ = first.surface
        start = Pose(x, y - 0.06, travel_z, *NEEDLE_DOWN_ROTVEC)
    peaks = [_prediction(p, protocol, t[0], t[1], session.predictions).peak_n
             for t in trial_order(protocol)]
    plan = build_plan(protocol, rig, start=start, predicted_peaks=peaks)
    info: dict[str, object] = {
        "operator": "offline", "notes": "", "protocol_path": "<generated: offline_series>", "rig_path": "",
        "model": p.name, "protocol_bytes": protocol_bytes, "simulated_offline": True,
    }
    limits = SafetyLimits(max_force_n=min(protocol.limits.max_force_n, rig.limits.max_force_n),
                          max_depth_mm=min(protocol.limits.max_depth_mm, rig.limits.max_depth_mm),
                          force_stale_s=rig.limits.force_stale_s, robot_stale_s=rig.limits.robot_stale_s,
                          workspace=protocol.limits.workspace or rig.limits.workspace)
    meta = RunMetadata(plan, rig, limits, out_dir, info)
    return p, plan, meta, start


def record_trial(path: str | Path, params: ModelParams | str, speed_mm_s: float, depth_mm: float, *, seed: int,
                 gel: bool = True, repeat: int = 1, protocol: Protocol | None = None,
                 protocol_bytes: bytes | None = None, start: Pose | None = None, sensor_age_s: float = 10.0,
                 previous_offset: Wrench | None = None, ur_frequency_hz: float = 125.0,
                 sensor_errors: SensorErrors | None = None, noise: bool = True) -> TrialTruth:
    """Record one rig trial offline to ``path`` (an ``.mcap`` file that must not exist) and return its truth.

    :param params: the tissue: a :class:`ModelParams`, a :data:`TRUTH_SETS` name or a preset name.
    :param seed: seeds the sensor's bias drift and noise and the streams' relative timing.
    :param gel: False: no gel under the site (the trial ends ``no_contact``).
    :param protocol: the protocol whose approach, zeroing, insertion and retraction settings and first site are used
        (default: the thesis' velocity-series settings); the trial's speed and depth are the arguments.
    :param start: the arm's pose before the trial (default: above a site 60 mm away at the travel height).
    :param sensor_age_s: how long the sensor has streamed (its drift and wander go on from there).
    :param previous_offset: the zero in use when the trial starts (default: a preflight zero just before it).
    """
    out = Path(path)
    if protocol is None:
        protocol, text = series_protocol([speed_mm_s], [depth_mm], 1, name="offline-trial")
    else:
        data = protocol.model_dump()
        data["series"] = {**data["series"], "speeds_mm_s": [float(speed_mm_s)], "depths_mm": [float(depth_mm)],
                          "repeats": 1}
        data["sites"] = data["sites"][:1]
        text = protocol_bytes if protocol_bytes is not None else _toml(data).encode("utf-8")
        protocol = protocol_from_dict(data, "<offline trial protocol>")
    session = _Session(sensor_age_s=sensor_age_s, offset=previous_offset)
    p, plan, meta, start = _prepare(params, protocol, text, out.parent, ur_frequency_hz, start, session)
    trial = plan.trials[0]
    if repeat != trial.repeat:
        trial = Trial(trial.index, trial.site, trial.speed_mm_s, trial.depth_mm, repeat, trial.phases,
                      trial.predicted_peak_n)
    truth, _ = _simulate_trial(out, trial, plan, meta, p, seed=seed, gel=gel, start=start, session=session,
                               ur_frequency_hz=ur_frequency_hz, sensor_errors=sensor_errors or SensorErrors(),
                               noise=noise)
    return truth


def record_series(out_dir: str | Path, params: ModelParams | str, speeds: Sequence[float], depths: Sequence[float],
                  repeats: int = 1, seed: int = 0, *, gel: bool = True, order: str = "speed_first",
                  name: str | None = None, ur_frequency_hz: float = 125.0, sensor_errors: SensorErrors | None = None,
                  noise: bool = True, progress: Callable[[TrialTruth], None] | None = None) -> list[TrialTruth]:
    """Record a series offline into ``out_dir`` (created; must hold no recordings yet): one MCAP file per trial,
    named as the runner names them, and an ``index.csv`` as the runner writes it.

    The trials follow one another on one simulated rig: the sensor's drift goes on from trial to trial and each
    trial starts with the zero of the one before (the first with a preflight zero).  Each trial's seed is drawn from
    ``seed`` (in its truth).

    :param progress: called after each trial with its truth.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if any(out.glob("*.mcap")):
        raise ConfigError(f"{out}: already holds recordings; give an empty folder")
    p = truth_params(params)
    protocol, text = series_protocol(speeds, depths, repeats, name=name or f"offline-{p.name}", order=order)
    session = _Session(sensor_age_s=5.0 + float(_rng(seed).uniform(0.0, 60.0)))
    p, plan, meta, start = _prepare(p, protocol, text, out, ur_frequency_hz, None, session)
    seeds = np.random.SeedSequence([int(seed), 11]).generate_state(len(plan.trials))
    truths: list[TrialTruth] = []
    results: list[TrialResult] = []
    here = start
    for trial, trial_seed in zip(plan.trials, seeds, strict=True):
        path = out / f"{trial.slug}.mcap"
        truth, result = _simulate_trial(path, trial, plan, meta, p, seed=int(trial_seed), gel=gel, start=here,
                                        session=session, ur_frequency_hz=ur_frequency_hz,
                                        sensor_errors=sensor_errors or SensorErrors(), noise=noise)
        here = site_pose(trial.site, (plan.travel_z_m - trial.site.surface[2]) * 1000.0)
        truths.append(truth)
        results.append(result)
        write_index(out / "index.csv", [r.index_row(out) for r in results])
        if progress is not None:
            progress(truth)
    return truths

