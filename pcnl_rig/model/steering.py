"""Steering to the moving target with the thesis' two PI loops (thesis 3.6).

The world frame is rotated about the insertion axis x so that the tip's deflection lies along y'.  PI 1 acts on
|areaY' − tipY'|, PI 2 on areaX − tipX; the sum of their outputs is the position command of the prismatic joint at
the needle base along x, which the base follows within the robot's speed limit (``controller.max_speed_m_s``).
The run ends when the tip is inside the target (a sphere of ``target.radius_m``) or after ``controller.max_time_s``.
The miss distance is the tip's distance from the target centre in the plane normal to x at arrival, as the thesis
reports it (y and z).
"""

from __future__ import annotations

import math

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
    if batch.size == 1 and not batch.get("grid.enabled")[0] > 0.5:
        return _reach_one(batch)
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


def _reach_one(batch: ParamBatch) -> dict[str, np.ndarray]:
    """The same loop as :func:`reach_target` for one set, in floats plus one small matrix product per step."""
    p = batch.params(0)
    c, d, tg = p.controller, p.deflection, p.target
    dt = c.dt_s
    chain = LateralChain(batch, dt)
    n = chain.mat.n
    # Augmented state [θ; ω; f]: one matrix product per step advances the chain and applies the explicit force f.
    systems = {}
    for flag in (False, True):
        phi, gamma = chain.linear_system(flag)
        aug = np.zeros((2 * n + 1, 2 * n + 1))
        aug[:-1, :-1], aug[:-1, -1] = phi, gamma
        systems[flag] = aug
    outputs = np.zeros((2, 2 * n + 1))
    outputs[0, :n], outputs[1, :n] = chain.j_tip[0], chain.j_att[0]
    z = np.zeros(2 * n + 1)
    at_rest = True
    angle = math.radians(d.force_angle_deg)
    dir_y, dir_z = math.sin(angle), math.cos(angle)
    omega = 2 * math.pi / tg.period_s
    ph, ph_z = math.radians(tg.phase_deg), math.radians(tg.phase_z_deg)
    ay, az = 0.5 * tg.range_y_m, 0.5 * tg.range_z_m
    x = c.start_depth_m
    i1 = i2 = 0.0
    t = 0.0
    t_arr = math.nan
    miss = math.nan
    arrived = False
    step_max = c.max_speed_m_s * dt
    # Plain locals: attribute look-ups on the frozen models would cost more than the arithmetic in this loop.
    kp1, ki1, kp2, ki2, start, max_depth = c.kp1, c.ki1, c.kp2, c.ki2, c.start_depth_m, c.max_depth_m
    depth, r2, ratio, t_end = tg.depth_m, tg.radius_m**2, tg.z_frequency_ratio, c.max_time_s
    enabled, attach, l0, k, a, p_t = d.enabled, d.attach_behind_tip_m, d.natural_length_m, d.k, d.a, d.cubic_time_power
    f0, w0 = d.forcing_amplitude_n, d.forcing_omega_rad_s
    sys_on, sys_off = systems[True], systems[False]
    sin, cos, sqrt = math.sin, math.cos, math.sqrt
    for _ in range(math.ceil(t_end / dt) + 1):
        w, w_a = (outputs @ z).tolist()
        yc = ay * sin(omega * t + ph)
        zc = az * sin(ratio * omega * t + ph_z)
        dy, dz = w * dir_y - yc, w * dir_z - zc
        lateral2 = dy * dy + dz * dz
        if (x - depth) ** 2 + lateral2 <= r2:
            arrived, t_arr, miss = True, t, sqrt(lateral2) * 1e3
            break
        if t >= t_end:
            miss = sqrt(lateral2) * 1e3
            break
        e1 = abs(yc * dir_y + zc * dir_z - w)
        e2 = depth - x
        i1 += e1 * dt
        i2 += e2 * dt
        command = start + (kp1 * e1 + ki1 * i1) + (kp2 * e2 + ki2 * i2)
        x = min(x + min(max(command - x, -step_max), step_max), max_depth)
        if enabled and x >= attach:
            t1 = t + dt
            s = l0 - w_a
            tw = t1**p_t if p_t != 0 else 1.0
            z[-1] = k * l0 + a * tw * s**3 + (f0 * cos(w0 * t1) if f0 else 0.0) - k * w_a
            z = sys_on @ z
            at_rest = False
        elif not at_rest:  # a straight needle at rest stays so; skip the product until the tip reaches tissue
            z[-1] = 0.0
            z = sys_off @ z
        t += dt
    return {"arrival_time_s": np.array([t_arr]), "miss_distance_mm": np.array([miss]),
            "arrived": np.array([arrived]), "final_depth_mm": np.array([x * 1e3])}
