"""What a real FT300 adds to the true wrench: a static bias, slow drift and noise, all seeded.

Figures from the reference: noise Fx, Fy 1.2 N, Fz 0.5 N, Mx, My 0.02 N·m, Mz 0.03 N·m (taken here as standard
deviations — the datasheet does not say which statistic it quotes, so this errs on the noisy side); raw offsets at rest
of tens of newtons (−20.7, 22.0, −48.7 N were reported); Fz drifting 3–10 N after a restart (modelled as a slow,
seeded linear drift plus a slow sinusoidal wander, a few newtons over tens of minutes).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from pcnl_rig.records import Wrench

#: The FT300 datasheet's signal noise, per axis.
FT300_NOISE = Wrench(1.2, 1.2, 0.5, 0.02, 0.02, 0.03)
#: A plausible raw offset at rest (the values reported by users of real sensors).
TYPICAL_BIAS = Wrench(-20.7, 22.0, -48.7, 0.35, -0.28, 0.06)
#: Largest linear drift rates (per minute) and slow-wander amplitudes.
DRIFT_PER_MIN = Wrench(0.1, 0.1, 0.3, 0.002, 0.002, 0.002)
WANDER_AMPLITUDE = Wrench(0.5, 0.5, 2.0, 0.01, 0.01, 0.01)


@dataclass(frozen=True, slots=True)
class SensorErrors:
    """Parameters of the error model.

    :param bias: static offset added to every reading.
    :param noise_std: standard deviation of the white noise per axis.
    :param drift_per_min: largest linear drift per axis (N/min, N·m/min); the actual rate is drawn, seeded, in ±this.
    :param wander_amplitude: amplitude of a slow sinusoid per axis (period 10–30 min, phase seeded).
    """

    bias: Wrench = TYPICAL_BIAS
    noise_std: Wrench = FT300_NOISE
    drift_per_min: Wrench = DRIFT_PER_MIN
    wander_amplitude: Wrench = WANDER_AMPLITUDE


class SensorErrorModel:
    """Adds bias, drift and noise to true wrenches; deterministic for a given seed and sequence of calls."""

    def __init__(self, errors: SensorErrors, *, seed: int = 0, noise: bool = True, t0_ns: int = 0) -> None:
        self.errors = errors
        self.noise = noise
        self._rng = np.random.default_rng(seed)
        self._t0_ns = t0_ns
        self._rate = np.array(errors.drift_per_min.as_tuple()) * self._rng.uniform(-1, 1, 6)
        self._period_s = self._rng.uniform(600, 1800, 6)
        self._phase = self._rng.uniform(0, 2 * math.pi, 6)
        self._bias = np.array(errors.bias.as_tuple())
        self._std = np.array(errors.noise_std.as_tuple())
        self._wander = np.array(errors.wander_amplitude.as_tuple())
        self._lock = threading.Lock()

    def offset_at(self, t_mono_ns: int) -> np.ndarray:
        """Bias plus drift at a time (no noise)."""
        t = (t_mono_ns - self._t0_ns) / 1e9
        wander = self._wander * (np.sin(2 * math.pi * t / self._period_s + self._phase) - np.sin(self._phase))
        return self._bias + self._rate * (t / 60.0) + wander

    def apply(self, true: Wrench, t_mono_ns: int) -> Wrench:
        """What the sensor reads for a true wrench at a time."""
        values = np.array(true.as_tuple()) + self.offset_at(t_mono_ns)
        if self.noise:
            with self._lock:  # the serial and the URCap threads share the generator
                values = values + self._rng.standard_normal(6) * self._std
        return Wrench(*(float(v) for v in values))
