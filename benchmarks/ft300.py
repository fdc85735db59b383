"""FT300 figures: stream-parser throughput on clean and 5 %-corrupted input; reader-thread CPU share at 100 Hz.

Run: ``.venv/bin/python benchmarks/ft300.py [--frames N] [--seconds S]``.  Goal: ≥ 200 000 frames/s clean (2000× the
sensor's rate).  Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pcnl_rig.drivers.ft300 import FT300, codec
from pcnl_rig.records import Wrench
from pcnl_rig.sim_doubles.ft300 import ConstantWrench, FT300Double


def make_stream(n: int, corrupt_rate: float, seed: int = 0) -> tuple[bytes, int]:
    """``n`` frames of random counts; a fraction gets a corrupted CRC.  Returns the bytes and the valid-frame count."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(-32768, 32768, size=(n, 6))
    out = bytearray()
    valid = 0
    for row in counts:
        frame = bytearray(codec.encode_stream_counts([int(v) for v in row]))
        if rng.random() < corrupt_rate:
            frame[14] ^= 0xA5
        else:
            valid += 1
        out += frame
    return bytes(out), valid


def parser_rate(data: bytes, chunk: int, repeats: int = 3) -> tuple[float, int]:
    """Best-of-``repeats`` frames/s of :class:`StreamParser` fed ``chunk``-byte pieces."""
    best = 0.0
    frames = 0
    for _ in range(repeats):
        p = codec.StreamParser()
        t0 = time.perf_counter()
        for k in range(0, len(data), chunk):
            p.feed(data[k : k + chunk])
        dt = time.perf_counter() - t0
        frames = p.counters.frames
        best = max(best, frames / dt)
    return best, frames


def reader_cpu_share(seconds: float) -> tuple[float, float, int]:
    """CPU time of the driver's reader thread / wall time, with the double streaming at 100 Hz over a pty."""
    with FT300Double(ConstantWrench(Wrench(fz=-5.0)), seed=0, urcap=False) as sim, FT300.serial(sim.port_path) as ft:
        ft.start_stream()
        thread = ft._thread  # the reader thread, to read its own CPU clock
        assert thread is not None and thread.ident is not None
        clock = time.pthread_getcpuclockid(thread.ident)
        c0, w0, n0 = time.clock_gettime(clock), time.perf_counter(), ft.counters.samples
        time.sleep(seconds)  # measuring over a wall-clock window
        c1, w1, n1 = time.clock_gettime(clock), time.perf_counter(), ft.counters.samples
    return (c1 - c0) / (w1 - w0), (n1 - n0) / (w1 - w0), n1 - n0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    for label, rate in (("clean", 0.0), ("5 % corrupted CRC", 0.05)):
        data, valid = make_stream(args.frames, rate)
        for chunk in (16, 4096):
            fps, frames = parser_rate(data, chunk)
            print(f"stream parser, {label:18s} chunks of {chunk:5d} B: {fps:12,.0f} frames/s "
                  f"({frames} of {valid} valid frames kept, {fps / 100:,.0f}× the sensor's rate)")
    share, hz, n = reader_cpu_share(args.seconds)
    print(f"reader thread at 100 Hz over a pty: {share * 100:.2f} % of one core ({hz:.1f} samples/s, {n} samples)")


if __name__ == "__main__":
    main()
