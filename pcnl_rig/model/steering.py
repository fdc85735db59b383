"""Steering to the moving target with the thesis' two PI loops (thesis 3.6).

The world frame is rotated about the insertion axis x so that the tip's deflection lies along y'.  PI 1 acts on
|areaY' − tipY'|, PI 2 on areaX − tipX; the sum of their outputs is the position command of the prismatic joint at
the needle base along x, which the base follows within the robot's speed limit (``controller.max_speed_m_s``).
The run ends when the tip is inside the target (a sphere of ``target.radius_m``) or after ``controller.max_time_s``.
The miss distance is the tip's distance from the target centre in the plane normal to x at arrival, as the thesis
reports it (y and z).
"""

from __future__ import annotations

import numpy as np

from pcnl_rig.model.batch import ParamBatch, as_batch
from pcnl_rig.model.needle import LateralChain
from pcnl_rig.model.params import ModelParams
from pcnl_rig.model.target import TargetMotion


def reach_target(params: ModelParams | ParamBatch) -> dict[str, np.ndarray]:
    """Steer every set of the batch to its moving target.

    :returns: ``arrival_time_s`` (NaN if not arrived), ``miss_distance_mm`` (at arrival, or at the end if not
        arrived), ``arrived`` (bool), ``final_depth_mm``.
    """
    batch = as_batch(params)
    g = batch.get
    dt = batch.base.controller.dt_s
    chain = LateralChain(batch, dt)
    target = TargetMotion(batch)
    kp1, ki1, kp2, ki2 = g("controller.kp1"), g("controller.ki1"), g("controller.kp2"), g("controller.ki2")
    vmax = g("controller.max_speed_m_s")
    start = g("controller.start_depth_m")
    t_end = g("controller.max_time_s")
    depth_limit = g("controller.max_depth_m")
    attach_depth = g("deflection.attach_behind_tip_m")
    angle = np.radians(g("deflection.force_angle_deg"))
    dir_y, dir_z = np.sin(angle), np.cos(angle)
    b = batch.size
    x = start.copy()
    i1 = np.zeros(b)
    i2 = np.zeros(b)
    arrived = np.zeros(b, dtype=bool)
    running = np.ones(b, dtype=bool)
    t_arr = np.full(b, np.nan)
    miss = np.full(b, np.nan)
    n_steps = int(np.ceil(float(t_end.max()) / dt))
    t = 0.0
    for _ in range(n_steps + 1):
        w = chain.tip_deflection()
        tip_y, tip_z = w * dir_y, w * dir_z
        yc, zc = target.centre(t)
        dy, dz = tip_y - yc, tip_z - zc
        lateral2 = dy * dy + dz * dz
        inside = running & ((x - target.depth) ** 2 + lateral2 <= target.radius**2)
        if inside.any():
            arrived |= inside
            t_arr = np.where(inside, t, t_arr)
            miss = np.where(inside, np.sqrt(lateral2) * 1e3, miss)
            running &= ~inside
        timeout = running & (t >= t_end)
        if timeout.any():
            miss = np.where(timeout, np.sqrt(lateral2) * 1e3, miss)
            running &= ~timeout
        if not running.any():
            break
        # Rotated frame: y' along the tip's deflection direction (the load plane), so tipY' = w.
        area_y_rot = yc * dir_y + zc * dir_z
        e1 = np.abs(area_y_rot - w)
        e2 = target.depth - x
        i1 += e1 * dt
        i2 += e2 * dt
        command = start + (kp1 * e1 + ki1 * i1) + (kp2 * e2 + ki2 * i2)
        x = np.where(running, np.minimum(x + np.clip(command - x, -vmax * dt, vmax * dt), depth_limit), x)
        chain.step(running & (x >= attach_depth), None)
        t += dt
    return {"arrival_time_s": t_arr, "miss_distance_mm": miss, "arrived": arrived, "final_depth_mm": x * 1e3}
