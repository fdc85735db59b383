"""The moving target: the bloodless area, moving with breathing in the plane normal to the insertion axis."""

from __future__ import annotations

import numpy as np

from pcnl_rig.model.batch import ParamBatch


class TargetMotion:
    """Centre of the target for a batch: y(t) = ½·range_y·sin(2πt/T + φ), z(t) = ½·range_z·sin(2π·r·t/T + φ_z)."""

    def __init__(self, batch: ParamBatch) -> None:
        g = batch.get
        self.radius = g("target.radius_m")
        self.depth = g("target.depth_m")
        self.ay, self.az = 0.5 * g("target.range_y_m"), 0.5 * g("target.range_z_m")
        self.omega = 2 * np.pi / g("target.period_s")
        self.ratio = g("target.z_frequency_ratio")
        self.phase, self.phase_z = np.radians(g("target.phase_deg")), np.radians(g("target.phase_z_deg"))

    def centre(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(y, z) of the centre at time ``t`` (each (B,), metres)."""
        y = self.ay * np.sin(self.omega * t + self.phase)
        z = self.az * np.sin(self.ratio * self.omega * t + self.phase_z)
        return y, z
