"""The needle chain against beam theory, and its integrator's energy behaviour."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcnl_rig.model import ModelParams, as_batch, preset
from pcnl_rig.model.needle import LateralChain, chain_matrices


def _needle(n: int, **deflection: float) -> ModelParams:
    base = preset("thesis")
    update = {"needle": base.needle.model_copy(update={"n_segments": n})}
    if deflection:
        update["deflection"] = base.deflection.model_copy(update=deflection)
    return base.model_copy(update=update)


@pytest.mark.parametrize("n", [5, 10, 50])
def test_static_tip_deflection_matches_euler_bernoulli(n: int) -> None:
    # A constant tip force: the deflection subsystem reduced to its forcing term (ω = 0), attached at the tip.
    force = 0.1
    params = _needle(n, k=0.0, a=0.0, c=0.0, natural_length_m=0.0, attach_behind_tip_m=0.0,
                     forcing_amplitude_n=force, forcing_omega_rad_s=0.0)
    params = params.model_copy(update={"needle": params.needle.model_copy(update={"alpha_s": 0.01})})
    chain = LateralChain(as_batch(params), h=0.01)
    on = np.array([True])
    for _ in range(3000):
        chain.step(on)
    nd = params.needle
    closed = force * nd.length_m**3 / (3 * nd.bending_stiffness_n_m2)
    ratio = float(chain.tip_deflection()[0]) / closed
    assert ratio == pytest.approx(1 - 1 / (4 * n * n), abs=2e-4)   # the mid-point chain's own error
    assert abs(ratio - 1) <= 1 / (4 * n * n) + 2e-4


def _cantilever_hz(p: ModelParams) -> float:
    nd = p.needle
    return 1.875104**2 * math.sqrt(nd.bending_stiffness_n_m2 / (nd.density_kg_m3 * nd.area_m2 * nd.length_m**4)) \
        / (2 * math.pi)


@pytest.mark.parametrize("n", [20, 50])
def test_first_bending_frequency_matches_cantilever(n: int) -> None:
    p = _needle(n)
    f1 = chain_matrices(as_batch(p)).natural_frequencies_hz()[0, 0]
    assert f1 == pytest.approx(_cantilever_hz(p), rel=0.05)


def test_free_vibration_period_in_time_domain() -> None:
    p = _needle(20)
    p = p.model_copy(update={"needle": p.needle.model_copy(update={"alpha_s": 0.0}),
                             "deflection": p.deflection.model_copy(update={"enabled": False})})
    f_ref = _cantilever_hz(p)
    h = 1 / f_ref / 400
    chain = LateralChain(as_batch(p), h=h)
    chain.theta[:] = 1e-3  # released from a bent shape
    off = np.array([False])
    tips = []
    for _ in range(1600):
        chain.step(off)
        tips.append(float(chain.tip_deflection()[0]))
    tip = np.asarray(tips)
    ups = np.flatnonzero((tip[:-1] < 0) & (tip[1:] >= 0))
    period = np.mean(np.diff(ups)) * h
    assert 1 / period == pytest.approx(f_ref, rel=0.05)


@pytest.mark.parametrize("alpha", [0.0, 2.58e-5, 1e-3])
def test_energy_never_grows_without_input(alpha: float) -> None:
    p = _needle(10)
    p = p.model_copy(update={"needle": p.needle.model_copy(update={"alpha_s": alpha}),
                             "deflection": p.deflection.model_copy(update={"enabled": False})})
    chain = LateralChain(as_batch(p), h=2e-4)
    rng = np.random.default_rng(7)
    chain.theta[:] = rng.normal(0, 1e-3, chain.theta.shape)
    chain.omega[:] = rng.normal(0, 1e-1, chain.omega.shape)
    energy = [float(chain.energy()[0])]
    for _ in range(500):
        chain.step(np.array([False]))
        energy.append(float(chain.energy()[0]))
    e = np.asarray(energy)
    assert np.all(np.diff(e) <= 1e-12 * e[0])
    assert e[-1] < e[0]


def test_grid_limits_deflection_at_entry() -> None:
    from pcnl_rig.model import batch_from_overrides, deflection

    base = preset("thesis")
    base = base.model_copy(update={"deflection": base.deflection.model_copy(update={"natural_length_m": 0.07,
                                                                                     "force_angle_deg": 40.0})})
    batch = batch_from_overrides(base, {"grid.enabled": np.array([0.0, 1.0, 1.0]),
                                        "grid.radius_m": np.array([1.1e-3, 1.1e-3, 1.7e-3])})
    out = deflection(batch)
    free, tight, loose = out["tip_deflection_mm"]
    assert tight < loose < free


def test_stiff_grid_contact_stays_bounded_and_tube_radius_matters() -> None:
    from pcnl_rig.model import batch_from_overrides, deflection

    base = preset("thesis")
    radii = np.array([0.5e-3, 1.1e-3, 1.7e-3])
    batch = batch_from_overrides(base, {
        "grid.enabled": np.ones(3), "needle.tip_radius_m": np.full(3, 0.6e-3), "grid.radius_m": radii,
        "grid.contact_stiffness": np.full(3, 9.0e7), "grid.contact_damping": np.full(3, 1.0),
        "deflection.natural_length_m": np.full(3, 0.07), "deflection.force_angle_deg": np.full(3, 40.0)})
    out = deflection(batch)["tip_deflection_mm"]
    free = deflection(base.model_copy(update={"deflection": base.deflection.model_copy(
        update={"natural_length_m": 0.07, "force_angle_deg": 40.0})}))["tip_deflection_mm"][0]
    assert np.all(np.isfinite(out)) and np.all(out > 0)
    assert np.all(np.diff(out) > 0)
    assert out[-1] < free


@pytest.mark.parametrize("power", [-1, 1, 2])
def test_time_weighted_cubic_variants_run(power: int) -> None:
    from pcnl_rig.model import deflection

    base = preset("thesis")
    p = base.model_copy(update={"deflection": base.deflection.model_copy(update={"cubic_time_power": power})})
    out = deflection(p)["tip_deflection_mm"][0]
    plain = deflection(base)["tip_deflection_mm"][0]
    assert np.isfinite(out) and out > 0
    assert out != plain
