"""Shared helpers of the recording tests: a seeded stream of rig data covering every topic."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from pathlib import Path

from pcnl_rig.recording import Recorder
from pcnl_rig.records import Pose, RobotState, Wrench, WrenchSample

#: Awkward floats that must survive the round trip bit for bit.
EDGE_FLOATS = (-0.0, 5e-324, 2.2250738585072014e-308, 1e308, -1.7976931348623157e308, 0.1 + 0.2, 1 / 3,
               -2.5e-300, 123456789.12345679, 1e-7, 9007199254740993.0)


@dataclass
class Recorded:
    """What a test fed to the recorder, to compare with what loads."""

    states: list[RobotState] = field(default_factory=list)
    wrenches: list[tuple[WrenchSample, Wrench]] = field(default_factory=list)
    needle: list[tuple[int, float, float, float]] = field(default_factory=list)
    predictions: list[tuple[int, dict[str, float]]] = field(default_factory=list)
    events: list[tuple[str, str, int | None, dict[str, object]]] = field(default_factory=list)
    logs: list[tuple[int, str, str]] = field(default_factory=list)


def _f(rnd: random.Random, i: int) -> float:
    if i % 97 == 0:
        return EDGE_FLOATS[(i // 97) % len(EDGE_FLOATS)]
    return rnd.uniform(-50.0, 50.0) * 10.0 ** rnd.randint(-6, 3)


def feed(rec: Recorder, seed: int = 7, n_wrench: int = 1500, t0_ns: int = 10_000_000_000) -> Recorded:
    """Feed a 500 Hz wrench + 125 Hz robot/needle + prediction stream with phases and logs; return what was fed."""
    rnd = random.Random(seed)
    out = Recorded()
    rec.phase("approach", trial=0, speed_mm_s=5.0)
    out.events.append(("phase", "approach", 0, {"speed_mm_s": 5.0}))
    k = 0
    for i in range(n_wrench):
        t = t0_ns + i * 2_000_000
        raw = Wrench(*(_f(rnd, k + j) for j in range(6)))
        k += 6
        zeroed = raw - Wrench(0.5, -0.25, 1.0, 0.01, 0.02, -0.03)
        sample = WrenchSample(t, raw)
        rec.record_wrench(sample, zeroed)
        out.wrenches.append((sample, zeroed))
        if i % 4 == 0:
            pose = Pose(*(_f(rnd, k + j) for j in range(3)), 0.0, math.pi * 0.999, 0.01 * (i % 7))
            k += 3
            st = RobotState(t_mono_ns=t + 123, controller_time_s=1000.0 + i * 0.002, tcp_pose=pose,
                            tcp_speed=tuple(_f(rnd, k + j) for j in range(6)),
                            q=tuple(_f(rnd, k + j + 6) for j in range(6)), qd=(0.0,) * 6,
                            robot_mode=7, safety_mode=1, runtime_state=2, robot_status_bits=3,
                            safety_status_bits=1, program_state=i % 3)
            k += 12
            rec.record_robot_state(st)
            out.states.append(st)
            needle = (t + 456, _f(rnd, k), 5.0, _f(rnd, k + 1))
            k += 2
            rec.record_needle(*needle)
            out.needle.append(needle)
            pred = {"depth_mm": needle[1], "axial_force_n": _f(rnd, k), "friction_n": _f(rnd, k + 1)}
            k += 2
            rec.record_prediction(t + 789, **pred)
            out.predictions.append((t + 789, pred))
        if i == n_wrench // 2:
            rec.phase("insert", trial=1, target_depth_mm=40.0)
            out.events.append(("phase", "insert", 1, {"target_depth_mm": 40.0}))
            rec.event("command", "moveL", trial=1, target=[0.1, 0.2, 0.3], blocking=True)
            out.events.append(("command", "moveL", 1, {"target": [0.1, 0.2, 0.3], "blocking": True}))
            rec.log("warning", "force rising fast", "pcnl_rig.test")
            out.logs.append((3, "force rising fast", "pcnl_rig.test"))
    rec.event("note", "gel looked cloudy", operator_note="batch 12 ü")
    out.events.append(("note", "gel looked cloudy", None, {"operator_note": "batch 12 ü"}))
    return out


def record_run(path: Path, seed: int = 7, **kwargs: object) -> Recorded:
    """Record a complete run (status success) to ``path``."""
    run_start = {"run_id": f"test-{seed}", "operator": "tester", "protocol_name": "p1", "protocol_hash": "abc",
                 "gel_batch": 12, "sensor": {"serial": "FT-1", "zero_offsets": [0.5, -0.25, 1.0, 0.01, 0.02, -0.03]}}
    attachments = {"protocol.toml": (b'name = "p1"\nspeed_mm_s = 5.0\n', "application/toml"),
                   "rig.toml": (b"[robot]\nhost = '127.0.0.1'\n", "application/toml")}
    with Recorder(path, run_start=run_start, attachments=attachments, **kwargs) as rec:  # type: ignore[arg-type]
        fed = feed(rec, seed)
        rec.stop("success", "all trials done")
    return fed
