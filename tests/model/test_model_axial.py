"""The axial interaction: against an independent solve_ivp reference, batch/scalar agreement, the stepper."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pcnl_rig.model import (
    InsertionStepper,
    ModelParams,
    MotionProfile,
    preset,
    run_profile,
    simulate_insertion,
    stack_params,
)


def _reference_force(p: ModelParams, t: np.ndarray, x0: float, v: float) -> np.ndarray:
    """Axial force of a constant-velocity insertion, integrated by solve_ivp (Radau, tight) with puncture events.

    Written from the equations in docs/model.md, independently of pcnl_rig.model.axial.
    """
    layers = p.tissue.layers
    tops = np.cumsum([0.0] + [ly.thickness_m for ly in layers])[:-1]
    x = x0 + v * t
    force = np.zeros_like(t)
    for k, ly in enumerate(layers):
        top = tops[k]
        t_contact = (top - x0) / v  # the surface is at rest until touched
        if t_contact >= t[-1]:
            break
        kc, bc, ks, bs, fp = ly.contact_stiffness, ly.contact_damping, ly.stiffness, ly.damping, ly.puncture_force_n

        def rhs(_t: float, u: np.ndarray, kc=kc, bc=bc, ks=ks, bs=bs, top=top) -> np.ndarray:
            return np.array([(kc * (x0 + v * _t - top - u[0]) + bc * v - ks * u[0]) / (bc + bs)])

        def pierce(_t: float, u: np.ndarray, kc=kc, fp=fp, top=top) -> float:
            return kc * (x0 + v * _t - top - u[0]) - fp

        pierce.terminal = True  # type: ignore[attr-defined]
        sol = solve_ivp(rhs, (t_contact, t[-1]), [0.0], method="Radau", rtol=1e-11, atol=1e-15, events=pierce,
                        dense_output=True)
        t_p = sol.t_events[0][0] if sol.t_events[0].size else np.inf
        contact = (t >= t_contact) & (t < t_p)
        u = sol.sol(t[contact])[0]
        delta = x[contact] - top - u
        ddot = v - (kc * delta + bc * v - ks * u) / (bc + bs)
        fn = np.maximum(kc * delta + bc * ddot, 0.0)
        mu = ly.contact_friction_kinetic + (ly.contact_friction_static - ly.contact_friction_kinetic) * \
            np.exp(-((ddot / ly.stribeck_velocity_m_s) ** 2))
        force[contact] += fn * (1 + mu)
        if not np.isfinite(t_p):
            break
        # After the puncture: Karnopp sliding friction along the shaft in the layer plus cutting at the tip.
        after = t >= t_p
        length = np.clip(x - top, 0.0, ly.thickness_m)
        s = ly.friction_coulomb_pos_n_m + ly.friction_viscous_pos_n_s_m2 * v
        tip_inside = (x > top) & (x <= top + ly.thickness_m)
        force += np.where(after, s * length + np.where(tip_inside, ly.cutting_force_n, 0.0), 0.0)
    return force


@pytest.mark.parametrize("speed_mm_s", [5.8, 20.0, 60.0])
def test_axial_force_matches_solve_ivp_reference(speed_mm_s: float) -> None:
    p = preset("thesis")
    v = speed_mm_s * 1e-3
    # Start off-grid so that no sample falls exactly on the contact instant, where a Kelvin–Voigt contact jumps by
    # b_c·v and either side of the jump would be "right".
    x0 = -1.0e-3 - 0.37 * v * 1e-3
    dt = 1e-3 if speed_mm_s < 30 else 2e-4
    t = np.arange(0.0, (0.015 - x0) / v, dt)          # through layer 0 into layer 1 (a second puncture)
    profile = MotionProfile(t_s=t, depth_m=x0 + v * t, velocity_m_s=np.full_like(t, v))
    model = run_profile(p, profile).axial_force_n[0]
    ref = _reference_force(p, t, x0, v)
    peak = np.max(np.abs(ref))
    assert peak > 1.0
    assert np.max(np.abs(model[1:] - ref[1:])) <= 0.01 * peak


def test_batch_of_identical_sets_gives_identical_results_and_matches_scalar_path() -> None:
    p = preset("thesis")
    single = simulate_insertion(p, 20.0, 30.0, dwell_s=0.3, retract=True)
    many = simulate_insertion(stack_params([p] * 20), 20.0, 30.0, dwell_s=0.3, retract=True)   # the numpy path
    few = simulate_insertion(stack_params([p] * 3), 20.0, 30.0, dwell_s=0.3, retract=True)    # the float path
    assert np.array_equal(few.axial_force_n[0], few.axial_force_n[2])
    np.testing.assert_allclose(few.axial_force_n, many.axial_force_n[:3], rtol=0, atol=1e-12)
    assert np.array_equal(many.axial_force_n[0], many.axial_force_n[1])
    assert np.array_equal(many.axial_force_n[0], many.axial_force_n[2])
    np.testing.assert_allclose(many.axial_force_n[0], single.axial_force_n[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(many.puncture_depth_mm[0], single.puncture_depth_mm[0], rtol=1e-12)


def test_gel10_insertion_is_believable_and_below_rig_limit() -> None:
    res = simulate_insertion(preset("gel10"), 20.0, 50.0)
    f = res.axial_force_n[0]
    assert 0.5 < f.max() < 60.0
    assert res.punctured[0, 0]
    assert 0.3 < res.puncture_depth_mm[0, 0] < 5.0            # ~1 mm of surface give before the puncture
    after = res.tip_depth_mm[0] > 10.0
    assert np.all(np.diff(f[after & (res.velocity_mm_s > 19.9)]) >= 0)   # friction grows with depth in tissue
    frame = res.to_frame()
    assert list(frame.columns)[:3] == ["t_s", "velocity_mm_s", "tip_depth_mm"]
    assert len(frame) == res.t_s.size


def test_retraction_reverses_friction() -> None:
    res = simulate_insertion(preset("gel10"), 20.0, 40.0, dwell_s=0.5, retract=True)
    f, v, inside = res.axial_force_n[0], res.velocity_mm_s, res.tip_depth_mm[0] > 2.0
    assert f[(v > 19.9) & inside].min() > 0
    assert f[(v < -19.9) & inside].max() < 0


def test_stepper_matches_simulation_and_survives_reinsertion() -> None:
    p = preset("gel10")
    stepper = InsertionStepper(p, dt_s=0.002)
    sim = simulate_insertion(p, 20.0, 40.0, dwell_s=0.4, retract=True, dt_s=0.002)
    outs = [stepper.step(float(t), float(x), float(v)) for t, x, v in
            zip(sim.t_s, sim.tip_depth_mm[0] * 1e-3, sim.velocity_mm_s * 1e-3, strict=True)]
    forces = np.array([o.axial_force_n for o in outs])
    np.testing.assert_allclose(forces[1:], sim.axial_force_n[0, 1:], atol=1e-9)
    assert outs[-1].punctured_layers == (True,)
    # Re-insert along the same channel: no second puncture, no cutting until past the deepest point reached.
    t0 = float(sim.t_s[-1])
    v = 0.02
    second = [stepper.step(t0 + 0.002 * (i + 1), -0.005 + v * 0.002 * (i + 1), v) for i in range(2700)]
    depth = np.array([o.depth_m for o in second])
    cut = np.array([o.cutting_force_n for o in second])
    normal = np.array([o.normal_force_n for o in second])
    assert np.all(normal == 0.0)
    assert np.all(cut[depth < 0.0399] == 0.0)
    assert np.any(cut[depth > 0.0401] > 0.0)
    stepper.reset()
    fresh = stepper.step(0.0, 0.0005, v)
    assert fresh.punctured_layers == (False,) and fresh.in_contact


def test_stepper_repeated_time_returns_previous_output() -> None:
    stepper = InsertionStepper(preset("gel10"))
    a = stepper.step(0.0, 0.0005, 0.02)
    assert stepper.step(0.0, 0.0009, 0.02) is a


def test_stepper_lateral_state_when_deflection_on() -> None:
    stepper = InsertionStepper(preset("thesis"))
    out = None
    for i in range(2000):
        out = stepper.step(0.002 * i, min(-0.002 + 0.02 * 0.002 * i, 0.05), 0.02 if i < 1300 else 0.0)
    assert out is not None
    fy, fz = out.lateral_force_n
    dy, dz = out.tip_deflection_m
    assert fy > 0 and fz > 0 and dy > 0 and dz > 0
    assert dy / dz == pytest.approx(np.tan(np.radians(preset("thesis").deflection.force_angle_deg)))


def test_stepper_lateral_state_clears_when_retracted_out_of_tissue() -> None:
    stepper = InsertionStepper(preset("thesis"))
    t = 0.0
    for i in range(1500):
        t = 0.002 * i
        stepper.step(t, -0.002 + 0.02 * t, 0.02)
    assert stepper.last.tip_deflection_m[0] > 0
    out = stepper.step(t + 0.5, 0.005, -0.02)   # a long cycle (sub-stepped by nobody): still finite and sane
    assert out.tip_deflection_m == (0.0, 0.0) and out.lateral_force_n == (0.0, 0.0)
    assert out.axial_force_n < 0  # friction resists the retraction


def test_stepper_rejects_non_finite_input() -> None:
    from pcnl_rig.errors import ConfigError

    with pytest.raises(ConfigError, match="finite"):
        InsertionStepper(preset("gel10")).step(0.0, float("nan"), 0.0)


def test_irregular_time_steps_match_regular_ones() -> None:
    p = preset("gel10")
    regular = simulate_insertion(p, 20.0, 20.0, dt_s=5e-4)
    keep = np.r_[0, np.sort(np.random.default_rng(5).choice(np.arange(1, regular.t_s.size - 1),
                                                            regular.t_s.size // 3, replace=False)),
                 regular.t_s.size - 1]
    profile = MotionProfile(t_s=regular.t_s[keep], depth_m=regular.tip_depth_mm[0, keep] * 1e-3,
                            velocity_m_s=regular.velocity_mm_s[keep] * 1e-3)
    sparse = run_profile(p, profile)
    after = regular.tip_depth_mm[0, keep] > 3.0   # past the puncture: algebraic in depth and speed
    np.testing.assert_allclose(sparse.axial_force_n[0, after], regular.axial_force_n[0, keep][after], atol=1e-9)
    assert sparse.puncture_depth_mm[0, 0] == pytest.approx(regular.puncture_depth_mm[0, 0], abs=0.02)


def test_bad_profile_is_refused() -> None:
    from pcnl_rig.errors import ConfigError

    t = np.array([0.0, 0.1, 0.1])
    with pytest.raises(ConfigError, match="increase"):
        run_profile(preset("gel10"), MotionProfile(t_s=t, depth_m=np.zeros(3), velocity_m_s=np.zeros(3)))


def test_numpy_batch_path_equals_float_path_for_varied_sets() -> None:
    from pcnl_rig.model import batch_from_overrides

    base = preset("thesis")
    rng = np.random.default_rng(11)
    n = 24  # above the float-path limit, so the batch runs through the numpy path
    over = {}
    for i in range(len(base.tissue.layers)):
        layer = base.tissue.layers[i]
        for field in ("thickness_m", "stiffness", "damping", "contact_stiffness", "contact_damping",
                      "puncture_force_n", "cutting_force_n", "friction_coulomb_pos_n_m", "friction_coulomb_neg_n_m",
                      "friction_viscous_pos_n_s_m2", "relaxation_time_s"):
            value = getattr(layer, field) or 1.0
            over[f"tissue.layers.{i}.{field}"] = value * rng.uniform(0.5, 1.5, n)
    batch = batch_from_overrides(base, over)
    together = simulate_insertion(batch, 15.0, 35.0, dwell_s=0.3, retract=True)
    for i in (0, 7, 23):
        alone = simulate_insertion(batch.params(i), 15.0, 35.0, dwell_s=0.3, retract=True)
        np.testing.assert_allclose(together.axial_force_n[i], alone.axial_force_n[0], rtol=0, atol=1e-10)
        np.testing.assert_allclose(together.puncture_depth_mm[i], alone.puncture_depth_mm[0], rtol=1e-10)
        np.testing.assert_allclose(together.surface_displacement_mm[i], alone.surface_displacement_mm[0], atol=1e-12)
