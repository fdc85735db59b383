"""UR driver and double speed figures (printed, never asserted).

    .venv/bin/python benchmarks/ur.py [--seconds 60]

1. Decode time per RTDE package for a 20-field recipe (framer + decode + unpack into a dict).
2. N s at 500 Hz against the controller double (run as its own process): packages received, missed (controller
   timestamps skipped) and late (received more than 2 ms / 10 ms after the lower envelope of the clock fit), and the
   receive thread's CPU share (thread CPU time / wall time).
3. The double's send lateness against its absolute deadlines (p50, p99, max).
Goals: no missed packages and under 2 % of one core for the receive path at 500 Hz; p99 lateness under 1 ms.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time

import numpy as np

from pcnl_rig.drivers.ur import rtde_codec as c
from pcnl_rig.drivers.ur.rtde_client import RTDEClient, RTDEPackage

FIELDS_20 = ("timestamp", "target_q", "target_qd", "actual_q", "actual_qd", "actual_current", "actual_TCP_pose",
             "actual_TCP_speed", "actual_TCP_force", "target_TCP_pose", "target_TCP_speed", "robot_mode",
             "safety_mode", "runtime_state", "robot_status_bits", "safety_status_bits", "speed_scaling",
             "output_int_register_24", "output_int_register_25", "output_int_register_26")


def bench_decode(n: int = 50_000) -> None:
    from pcnl_rig.drivers.ur.rtde_variables import OUTPUT_VARIABLES
    from pcnl_rig.sim_doubles.ur.rtde_server import DEFAULTS

    types = [OUTPUT_VARIABLES[f] for f in FIELDS_20]
    recipe = c.Recipe(FIELDS_20, types, 1)
    wire = c.encode(c.DataPackage(1, recipe.pack([DEFAULTS[f] for f in FIELDS_20])))  # type: ignore[misc]
    framer = c.Framer()
    t0 = time.perf_counter()
    for _ in range(n):
        for t, p in framer.feed(wire):
            msg = c.decode_from_controller(t, p)
            assert isinstance(msg, c.DataPackage)
            dict(zip(recipe.names, recipe.unpack(msg.data), strict=True))
    dt = (time.perf_counter() - t0) / n
    print(f"decode, 20-field recipe ({len(wire)} bytes): {dt * 1e6:.1f} µs per package (framer + decode + dict)")


def bench_stream(seconds: float) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "pcnl_rig.sim_doubles.ur", "--frequency", "500", "--seconds",
                             str(seconds + 5)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    ep = json.loads(proc.stdout.readline())["ur"]
    stamps: list[float] = []
    rx: list[int] = []
    cpu: list[float] = []

    def on(pkg: RTDEPackage) -> None:
        stamps.append(pkg.controller_time_s)
        rx.append(pkg.t_mono_ns)
        if len(stamps) % 500 == 1:
            cpu.append(time.thread_time())

    client = RTDEClient(ep["host"], ep["rtde_port"], outputs=FIELDS_20[1:], frequency_hz=500.0, on_package=on)
    client.connect()
    wall0 = time.monotonic()
    time.sleep(seconds)  # the benchmark's measuring window
    wall = time.monotonic() - wall0
    client.close()
    cpu_s = (cpu[-1] - cpu[0]) if len(cpu) > 1 else float("nan")
    cpu_wall = (len(cpu) - 1) * 500 / 500.0
    ts = np.asarray(stamps)
    steps = np.round(np.diff(ts) * 500).astype(int)
    missed = int(np.sum(steps[steps > 1] - 1))
    host = np.asarray(rx, dtype=np.int64)
    # Delay against the lower envelope of (receipt - controller time): what the clock fit calls "least delayed".
    delay = (host - ts * 1e9) - np.min(host[: len(host) // 10] - ts[: len(ts) // 10] * 1e9)
    late2 = int(np.sum(delay > 2e6))
    late10 = int(np.sum(delay > 10e6))
    print(f"stream 500 Hz for {wall:.1f} s: {len(ts)} packages, controller timestamps skipped {missed} "
          f"(compare with the double's skipped cycles below: the rest were missed by the client), "
          f"late >2 ms {late2}, late >10 ms {late10}")
    print(f"receive thread CPU: {cpu_s:.3f} s over {cpu_wall:.1f} s = {100 * cpu_s / cpu_wall:.2f} % of one core")
    print(f"clock fit: drift {client.clock.drift_ppm:.1f} ppm")
    proc.terminate()
    tail = proc.communicate(timeout=20)[0].strip().splitlines()
    report = json.loads(tail[-1])["ur_report"] if tail else {}
    print(f"double send lateness: p50 {report.get('lateness_ms_p50', float('nan')):.3f} ms, "
          f"p99 {report.get('lateness_ms_p99', float('nan')):.3f} ms, max {report.get('lateness_ms_max', 0):.3f} ms; "
          f"{report.get('cycles')} cycles, {report.get('overruns')} skipped")


def bench_stop_latency(trials: int = 10) -> None:
    """Facade stop(): host call → first package showing deceleration, against the double in its own process."""
    from pcnl_rig.drivers.ur.ur5 import UR5
    from pcnl_rig.records import RobotState

    proc = subprocess.Popen([sys.executable, "-m", "pcnl_rig.sim_doubles.ur", "--frequency", "500"],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    ep = json.loads(proc.stdout.readline())["ur"]
    latencies: list[float] = []
    try:
        with UR5(ep["host"], rtde_port=ep["rtde_port"], dashboard_port=ep["dashboard_port"],
                 secondary_port=ep["secondary_port"], frequency_hz=500.0) as ur:
            for i in range(trials):
                seen: list[RobotState] = []
                cruising = threading.Event()

                def on(s: RobotState, seen: list[RobotState] = seen, cruising: threading.Event = cruising) -> None:
                    seen.append(s)
                    if float(np.linalg.norm(s.tcp_speed[:3])) > 0.0499:
                        cruising.set()

                unsubscribe = ur.subscribe(on)
                ur.insert(0.02 if i % 2 == 0 else -0.02, 0.05, 2.0, wait=False)
                cruising.wait(5)
                t0 = time.monotonic_ns()
                ur.stop(2.0)
                ur.wait_motion_done(5)
                unsubscribe()
                slower = next(s for s in seen if s.t_mono_ns > t0 and float(np.linalg.norm(s.tcp_speed[:3])) < 0.0499)
                latencies.append((slower.t_mono_ns - t0) / 1e6)
    finally:
        proc.terminate()
        proc.communicate(timeout=20)
    lat = np.asarray(latencies)
    print(f"stop latency (stop() → first decelerating package), {trials} trials at 500 Hz: "
          f"p50 {np.median(lat):.2f} ms, max {lat.max():.2f} ms")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=60.0)
    args = p.parse_args()
    bench_decode()
    threading.current_thread().name = "bench"
    bench_stream(args.seconds)
    bench_stop_latency()


if __name__ == "__main__":
    main()
