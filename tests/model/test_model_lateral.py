"""The quasi-static lateral needle against a solve_ivp integration of the full chain, and the grid in y and z."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pcnl_rig.model import ModelParams, as_batch, preset, reach_target
from pcnl_rig.model.lateral import LateralNeedle
from pcnl_rig.model.needle import chain_matrices


def _set(natural_length: float = 0.07, angle: float = 40.0, grid: bool = True, tube: float = 1.1e-3,
         tip: float = 0.6e-3, stiffness: float = 1.0e6, damping: float = 100.0) -> ModelParams:
    base = preset("thesis")
    return base.model_copy(update={
        "needle": base.needle.model_copy(update={"tip_radius_m": tip}),
        "deflection": base.deflection.model_copy(update={"natural_length_m": natural_length,
                                                         "force_angle_deg": angle}),
        "grid": base.grid.model_copy(update={"enabled": grid, "radius_m": tube, "contact_stiffness": stiffness,
                                             "contact_damping": damping})})


def _reference(p: ModelParams, depth: float, t_end: float, times: np.ndarray) -> np.ndarray:
    """Tip (y, z) of the full chain with its inertia: M·θ̈ + C·θ̇ + K·θ = Jₐᵀ·fₐ + Jₑᵀ·fₑ in each plane, by BDF.

    Written from the equations, independently of the model's stepping: fₐ = d·F(s) − c·ẇₐ with s = L0 − d·wₐ and
    F = k·s + a·s³; the tube pushes back with −k_g·(wₑ − ±gap) − b_g·ẇₑ on each axis where |wₑ| > gap.
    """
    mat = chain_matrices(as_batch(p))
    m, k, c = mat.mass[0], mat.stiffness[0], mat.damping[0]
    n = m.shape[0]
    d = p.deflection
    length = p.needle.length_m
    j_a = mat.jacobian(np.array([length - d.attach_behind_tip_m]))[0]
    j_e = mat.jacobian(np.array([length - depth]))[0]
    j_t = mat.jacobian(np.array([length]))[0]
    direction = np.array([math.sin(math.radians(d.force_angle_deg)), math.cos(math.radians(d.force_angle_deg))])
    gap = p.grid.radius_m - p.needle.tip_radius_m
    m_inv = np.linalg.inv(m)

    kg, bg = p.grid.contact_stiffness, p.grid.contact_damping

    def touching(th: np.ndarray, om: np.ndarray) -> list[float]:
        """+1 / −1 where the tube pushes on that axis, 0 where it does not."""
        signs = []
        for ax in range(2):
            w_e, v_e = th[ax] @ j_e, om[ax] @ j_e
            sign = math.copysign(1.0, w_e)
            push = -kg * (w_e - sign * gap) - bg * v_e
            signs.append(sign if p.grid.enabled and abs(w_e) > gap and push * sign < 0.0 else 0.0)
        return signs

    def rhs(_t: float, z: np.ndarray) -> np.ndarray:
        th, om = z[: 2 * n].reshape(2, n), z[2 * n:].reshape(2, n)
        s = d.natural_length_m - direction @ (th @ j_a)
        spring = d.k * s + d.a * s**3
        acc = np.empty((2, n))
        for ax, sign in enumerate(touching(th, om)):
            load = j_a * (direction[ax] * spring - d.c * (om[ax] @ j_a))
            if sign:
                load = load + j_e * (-kg * (th[ax] @ j_e - sign * gap) - bg * (om[ax] @ j_e))
            acc[ax] = m_inv @ (load - c @ om[ax] - k @ th[ax])
        return np.concatenate([om.ravel(), acc.ravel()])

    def jac(_t: float, z: np.ndarray) -> np.ndarray:
        # Piecewise linear but for the spring's cubic term: its exact Jacobian, so BDF needs no differencing.
        th, om = z[: 2 * n].reshape(2, n), z[2 * n:].reshape(2, n)
        s = d.natural_length_m - direction @ (th @ j_a)
        ds = -(d.k + 3 * d.a * s**2)
        out = np.zeros((4 * n, 4 * n))
        out[: 2 * n, 2 * n:] = np.eye(2 * n)
        signs = touching(th, om)
        for ax in range(2):
            rows = slice(2 * n + ax * n, 2 * n + (ax + 1) * n)
            stiff = k + (kg * np.outer(j_e, j_e) if signs[ax] else 0.0)
            damp = c + d.c * np.outer(j_a, j_a) + (bg * np.outer(j_e, j_e) if signs[ax] else 0.0)
            out[rows, ax * n:(ax + 1) * n] -= m_inv @ stiff
            out[rows, 2 * n + ax * n:2 * n + (ax + 1) * n] = -m_inv @ damp
            for bx in range(2):   # the spring couples the planes through s
                out[rows, bx * n:(bx + 1) * n] += m_inv @ np.outer(j_a * direction[ax], j_a * direction[bx] * ds)
        return out

    sol = solve_ivp(rhs, (0.0, t_end), np.zeros(4 * n), method="BDF", t_eval=times, rtol=1e-7, atol=1e-11,
                    jac=jac)
    assert sol.success
    th = sol.y[: 2 * n].reshape(2, n, -1)
    return np.einsum("n,anT->aT", j_t, th)


def _model(p: ModelParams, depth: float, h: float, times: np.ndarray) -> np.ndarray:
    needle = LateralNeedle(p, h)
    steps = np.round(times / h).astype(int)
    out = np.zeros((2, times.size))
    done = 0
    for i, target in enumerate(steps):
        while done < target:
            needle.step(True, p.needle.length_m - depth)
            done += 1
        out[:, i] = needle.tip
    return out


@pytest.mark.parametrize("grid", [False, True])
def test_quasi_static_needle_matches_full_chain_within_1_percent(grid: bool) -> None:
    p = _set(grid=grid)
    times = np.linspace(0.0, 4.0, 41)
    ref = _reference(p, 0.05, 4.0, times)
    model = _model(p, 0.05, 2e-3, times)
    if grid:
        needle = LateralNeedle(p, 2e-3)
        for _ in range(2000):
            needle.step(True, p.needle.length_m - 0.05)
        assert needle.touch == [True, True]   # the comparison covers the grid in contact on both axes
    for ax in range(2):
        peak = np.max(np.abs(ref[ax]))
        assert peak > 1e-4
        assert np.max(np.abs(model[ax] - ref[ax])) <= 0.01 * peak


def test_grid_contact_in_y_only_when_the_load_is_along_y() -> None:
    p = _set(angle=90.0, tube=0.9e-3)
    needle = LateralNeedle(p, 2e-3)
    for _ in range(3500):
        needle.step(True, p.needle.length_m - 0.05)
    assert needle.touch == [True, False]
    assert needle.f_grid[0] < 0.0 and needle.f_grid[1] == 0.0
    assert needle.tip[1] == pytest.approx(0.0, abs=1e-12)


def test_grid_contact_in_z_alone_changes_y_and_z_by_different_fractions() -> None:
    # At 40° from z the load's z part is the larger: a tube between the two entry displacements holds only z.
    free, held = LateralNeedle(_set(grid=False), 2e-3), LateralNeedle(_set(tube=2.0e-3), 2e-3)
    for _ in range(3500):
        free.step(True, 0.15)
        held.step(True, 0.15)
    assert held.touch == [False, True]
    assert abs(free.w_e[0]) < 1.4e-3 < abs(free.w_e[1])     # the free entry point: y inside the gap, z beyond
    frac_y, frac_z = held.tip[0] / free.tip[0], held.tip[1] / free.tip[1]
    assert frac_z < 0.95                     # the tube holds z
    assert frac_y > frac_z + 0.05            # and y much less (only through the spring's relief)


def test_grid_reduces_deflection_more_for_a_tighter_tube() -> None:
    tips = []
    for tube in (0.7e-3, 1.1e-3, 1.5e-3):
        needle = LateralNeedle(_set(tube=tube), 2e-3)
        for _ in range(3500):
            needle.step(True, 0.15)
        tips.append(math.hypot(*needle.tip))
    assert tips[0] < tips[1] < tips[2]


def _reach(**kw: float | bool) -> dict[str, np.ndarray]:
    p = _set(natural_length=0.05, angle=90.0, **kw)   # type: ignore[arg-type]
    return reach_target(p)


def test_reach_target_with_the_grid_differs_where_it_touches() -> None:
    free = _reach(grid=False)
    held = _reach(grid=True, tube=0.9e-3)
    wide = _reach(grid=True, tube=5e-3)               # a tube the needle never reaches
    assert float(held["grid_contact_s"][0]) > 0.5
    assert float(wide["grid_contact_s"][0]) == 0.0
    for key in ("arrival_time_s", "miss_distance_mm", "final_depth_mm"):
        assert float(wide[key][0]) == float(free[key][0])
    assert float(held["miss_y_mm"][0]) != pytest.approx(float(free["miss_y_mm"][0]), abs=0.05)


def test_entry_point_compliances_equal_the_closed_form() -> None:
    # LateralNeedle._entry sums the three entry-point compliances in one pass over the joints (the steering hot path);
    # they must equal compliance() term by term, on either side of every joint and at the ends.
    lat = LateralNeedle(preset("thesis"), 0.01)
    for entry in (1e-4, 0.02, 0.04, 0.0600001, 0.1, 0.139, 0.1899, 0.19):
        lat._entry_s = math.nan
        assert lat._entry(entry) == (lat.compliance(entry, lat.s_att), lat.compliance(entry, entry),
                                     lat.compliance(entry, lat.length))
