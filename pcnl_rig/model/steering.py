"""Steering to the moving target with the thesis' two PI loops (thesis 3.6), read as a *force* command.

The thesis: rotate the frame about x so that the tip's deflection lies along y'; PI 1 on |areaY' − tipY'|, PI 2 on
areaX − tipX, Kp = 1e-4, Ki = 128 and 10; "the sum of both outputs" drives the prismatic joint at the needle base.
Read as a *position* (or velocity), Ki = 128 on an error that is never negative integrates without bound (the command
passes metres per second); read as the joint's *force* (Simscape's "force provided by input"), the same sum is
resisted by the needle–tissue mechanics and the base moves as fast as the tissue lets it.  That is the reading here:

* the command F = Σ PI outputs (N) pushes the base along x; the needle is light (a few grams) and axially rigid,
  so its motion is quasi-static: F = R_axial(x, ẋ) + b_t·ẋ in tissue, where R_axial is the model's axial
  interaction (tip contact and puncture of each layer, cutting, Karnopp shaft friction; :mod:`pcnl_rig.model.axial`)
  and b_t = α_t·E_t·A/h the viscous drag of the tissue block (``controller.tissue_drag_n_s_m``; thesis: α_t 0.05 s,
  E_t 63 kPa, block face 10 × 12.5 cm, 5 cm deep → 787.5 N·s/m);
* above the surface nothing resists, so the base moves at the robot's speed bound ``controller.max_speed_m_s`` (a
  safety limit; the approach is 1 cm, a few tens of milliseconds at the default bound, and the result does not
  depend on the bound — a test varies it);
* the lateral state comes from :class:`~pcnl_rig.model.lateral.LateralNeedle` (deflection subsystem, template grid
  at the moving entry point).

The run ends when the tip is inside the target (a sphere of ``target.radius_m``) or after ``controller.max_time_s``.
The miss distance is the tip's distance from the target centre in the plane normal to x at arrival (y and z), as the
thesis reports it.  ``controller.command = "position"`` keeps the literal position reading for comparison (it runs
against the speed bound, which then sets the result — the reason it is not the default).
"""

from __future__ import annotations

import math

import numpy as np

from pcnl_rig.model.axial import AxialScalar
from pcnl_rig.model.batch import ParamBatch
from pcnl_rig.model.lateral import LateralNeedle
from pcnl_rig.model.params import ModelParams

#: Output keys of :func:`reach_target`.
REACH_OUTPUTS = ("arrival_time_s", "miss_distance_mm", "miss_at_arrival_mm", "miss_y_mm", "miss_z_mm", "arrived",
                 "final_depth_mm", "peak_speed_mm_s", "peak_tissue_speed_mm_s", "grid_contact_s")


def reach_target(params: ModelParams | ParamBatch) -> dict[str, np.ndarray]:
    """Steer every set of the batch to its moving target.

    :returns: (B,) arrays: ``arrival_time_s`` (NaN if not arrived), ``miss_distance_mm`` (at arrival, or at the end
        if not arrived) and its ``miss_y_mm`` / ``miss_z_mm`` parts, ``miss_at_arrival_mm`` (the same, NaN if not
        arrived: the thesis study's output), ``arrived`` (bool), ``final_depth_mm``,
        ``peak_speed_mm_s`` (the base's fastest advance: the speed bound, reached only above the surface),
        ``peak_tissue_speed_mm_s`` (fastest advance with the tip in tissue, which the mechanics set) and
        ``grid_contact_s`` (time the template grid touched the needle).
    """
    sets = [params] if isinstance(params, ModelParams) else [params.params(i) for i in range(params.size)]
    rows = [_reach_one(p) for p in sets]
    out = {key: np.array([r[key] for r in rows]) for key in REACH_OUTPUTS}
    out["arrived"] = out["arrived"].astype(bool)
    return out


def _reach_one(p: ModelParams) -> dict[str, float]:
    """One steering run in plain floats (the loop runs 100 times per simulated second)."""
    c, tg = p.controller, p.target
    dt = c.dt_s
    axial = AxialScalar(p)
    lateral = LateralNeedle(p, dt)
    force_mode = c.command == "force"
    x = c.start_depth_m
    axial.set_position(x)
    resist = 0.0
    i1 = i2 = 0.0
    t = 0.0
    omega = 2 * math.pi / tg.period_s
    ph, ph_z = math.radians(tg.phase_deg), math.radians(tg.phase_z_deg)
    ay, az, ratio = 0.5 * tg.range_y_m, 0.5 * tg.range_z_m, tg.z_frequency_ratio
    depth, r2 = tg.depth_m, tg.radius_m**2
    kp1, ki1, kp2, ki2 = c.kp1, c.ki1, c.kp2, c.ki2
    vmax, b_t, max_depth, start = c.max_speed_m_s, c.tissue_drag_n_s_m, c.max_depth_m, c.start_depth_m
    attach = p.deflection.attach_behind_tip_m
    length = p.needle.length_m
    dir_y, dir_z = lateral.dir
    sin, sqrt = math.sin, math.sqrt
    peak_v = prev_v = peak_tissue_v = 0.0
    relaxing = any(layer.relaxation_time_s > 0.0 for layer in p.tissue.layers)
    contact_t = 0.0
    result = {"arrival_time_s": math.nan, "arrived": 0.0}
    for _ in range(math.ceil(c.max_time_s / dt) + 1):
        wy, wz = lateral.tip
        yc = ay * sin(omega * t + ph)
        zc = az * sin(ratio * omega * t + ph_z)
        dy, dz = wy - yc, wz - zc
        lateral2 = dy * dy + dz * dz
        if (x - depth) ** 2 + lateral2 <= r2:
            result.update(arrival_time_s=t, arrived=1.0)
            break
        if t >= c.max_time_s:
            break
        # Rotated frame: y' along the tip's deflection (along the load direction while the needle is straight).
        w = sqrt(wy * wy + wz * wz)
        uy, uz = (wy / w, wz / w) if w > 1e-12 else (dir_y, dir_z)
        e1 = abs(yc * uy + zc * uz - w)
        e2 = depth - x
        i1 += e1 * dt
        i2 += e2 * dt
        command = (kp1 * e1 + ki1 * i1) + (kp2 * e2 + ki2 * i2)
        if force_mode:
            if x > 0.0 or axial.last.normal_n > 0.0:    # in tissue
                v = (command - resist) / b_t
            else:
                v = vmax if command > 0.0 else 0.0
        else:
            v = (start + command - x) / dt
        if v > vmax:        # comparisons, not min/max calls: this loop is the steering benchmark's hot path
            v = vmax
        elif v < -vmax:
            v = -vmax
        x1 = x + v * dt
        if x1 > max_depth:
            x1 = max_depth
        v = (x1 - x) / dt
        if v > peak_v:
            peak_v = v
        if x > 0.0 and v > peak_tissue_v:
            peak_tissue_v = v
        if not (v == 0.0 and prev_v == 0.0 and axial.punctured[-1] and not relaxing):
            resist = axial.step(x1, v, dt).axial_n   # at rest in open tissue the held friction stays as it is
            axial.events.clear()
        prev_v = v
        x = x1
        entry = length - x if x > 0.0 else None
        lateral.step(axial.punctured[0] and x >= attach, entry)
        if lateral.touch[0] or lateral.touch[1]:
            contact_t += dt
        t += dt
    wy, wz = lateral.tip
    yc = ay * sin(omega * t + ph)
    zc = az * sin(ratio * omega * t + ph_z)
    miss = math.hypot(wy - yc, wz - zc) * 1e3
    result.update(miss_distance_mm=miss, miss_at_arrival_mm=miss if result["arrived"] else math.nan,
                  miss_y_mm=abs(wy - yc) * 1e3, miss_z_mm=abs(wz - zc) * 1e3, final_depth_mm=x * 1e3,
                  peak_speed_mm_s=peak_v * 1e3,
                  peak_tissue_speed_mm_s=peak_tissue_v * 1e3,
                  grid_contact_s=contact_t)
    return result
