"""Where the simulated FT300's TRUE wrench comes from: a constant, a recorded trace, or the rig's shared world.

A source gives the wrench in the sensor frame before bias, noise and drift (the double adds those, seeded).  The rig's
convention: the needle axis is the sensor's z axis, and an insertion resistance (the tissue pushing back on the needle)
shows as a NEGATIVE fz.  :class:`pcnl_rig.sim_doubles.world.World` implements the same protocol.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import numpy as np
import pandas as pd

from pcnl_rig.errors import ConfigError
from pcnl_rig.records import Wrench

Axis = Literal["fx", "fy", "fz", "mx", "my", "mz"]
_AXES: tuple[Axis, ...] = ("fx", "fy", "fz", "mx", "my", "mz")


@runtime_checkable
class WrenchSource(Protocol):
    """Anything that can say what the sensor feels at a host monotonic time."""

    def wrench_at(self, t_mono_ns: int) -> Wrench:
        """The true wrench in the sensor frame (N, N·m) at ``t_mono_ns``."""
        ...


class ConstantWrench:
    """The same wrench at every time (a sensor at rest with a fixed load)."""

    def __init__(self, wrench: Wrench | None = None) -> None:
        self.wrench = wrench if wrench is not None else Wrench()

    def wrench_at(self, t_mono_ns: int) -> Wrench:
        return self.wrench


class CsvTrace:
    """A recorded force trace replayed in real time, e.g. the measured liver insertions.

    The CSV (optionally gzipped) needs a time column and a force column.  By default the liver files' axial force
    ``force_N`` (positive while inserting) becomes ``fz = -force_N``: the rig's convention puts the needle axis on the
    sensor's z axis with insertion resistance negative.  Time zero of the trace is the first call of
    :meth:`wrench_at` unless ``start_mono_ns`` is given; values are linearly interpolated; after the end the trace
    holds its last value, or starts again with ``loop=True``.

    :param path: the CSV file.
    :param time_column, force_column: column names (seconds, newtons).
    :param axis: the wrench component the force goes to.
    :param sign: multiplies the force (−1: insertion resistance as negative fz).
    :raises ConfigError: the file cannot be read or lacks the columns.
    """

    def __init__(self, path: str | Path, *, time_column: str = "time_s", force_column: str = "force_N",
                 axis: Axis = "fz", sign: float = -1.0, loop: bool = False, start_mono_ns: int | None = None) -> None:
        if axis not in _AXES:
            raise ConfigError(f"CsvTrace axis {axis!r}: allowed {', '.join(_AXES)}")
        try:
            frame = pd.read_csv(path, usecols=[time_column, force_column])
        except (OSError, ValueError) as err:
            raise ConfigError(f"{path}: cannot read columns {time_column!r}, {force_column!r}: {err}") from err
        t = frame[time_column].to_numpy(dtype=float)
        if len(t) < 2 or not np.all(np.diff(t) > 0):
            raise ConfigError(f"{path}: column {time_column!r} must hold at least two increasing times")
        self._t = t - t[0]
        self._f = frame[force_column].to_numpy(dtype=float) * sign
        self._axis = _AXES.index(axis)
        self._loop = loop
        self._start_ns = start_mono_ns
        self._lock = threading.Lock()

    @property
    def duration_s(self) -> float:
        return float(self._t[-1])

    def force_at(self, elapsed_s: float) -> float:
        """The (signed) force ``elapsed_s`` after the start of the trace."""
        if self._loop:
            elapsed_s %= self.duration_s
        return float(np.interp(elapsed_s, self._t, self._f))

    def wrench_at(self, t_mono_ns: int) -> Wrench:
        with self._lock:
            if self._start_ns is None:
                self._start_ns = t_mono_ns
            start = self._start_ns
        values = [0.0] * 6
        values[self._axis] = self.force_at(max(0.0, (t_mono_ns - start) / 1e9))
        return Wrench(*values)
