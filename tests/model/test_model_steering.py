"""Steering with the PI sum read as the joint force: timing from the mechanics, not from the speed bound."""

from __future__ import annotations

import numpy as np
import pytest

from pcnl_rig.model import ModelParams, preset, reach_target


def _run(**controller: float | str) -> dict[str, float]:
    base = preset("thesis")
    p = base.model_copy(update={
        "deflection": base.deflection.model_copy(update={"natural_length_m": 0.05, "force_angle_deg": 90.0}),
        "controller": base.controller.model_copy(update=controller)})
    return {k: float(v[0]) for k, v in reach_target(p).items()}


def test_arrival_does_not_depend_on_the_speed_bound() -> None:
    runs = [_run(max_speed_m_s=v) for v in (0.1, 0.25, 1.0)]
    arrivals = [r["arrival_time_s"] for r in runs]
    assert all(r["arrived"] for r in runs)
    assert max(arrivals) - min(arrivals) <= 0.1            # only the 1 cm approach in air shortens
    for r, bound in zip(runs, (100.0, 250.0, 1000.0), strict=True):
        assert r["peak_tissue_speed_mm_s"] < 0.5 * bound   # in tissue the mechanics set the speed


def test_position_reading_runs_into_the_speed_bound() -> None:
    # The literal reading: Ki = 128 on a never-negative error integrates without bound, so the bound sets the pace.
    slow, fast = _run(command="position", max_speed_m_s=0.01), _run(command="position", max_speed_m_s=0.02)
    assert slow["peak_tissue_speed_mm_s"] == pytest.approx(10.0, rel=1e-6)
    assert fast["peak_tissue_speed_mm_s"] == pytest.approx(20.0, rel=1e-6)


def test_higher_ki1_arrives_sooner_and_a_low_one_later() -> None:
    # Thesis 3.6: "low Ki of PI 1 makes the arrival exceed 10 s".
    low, nominal = _run(ki1=4.0), _run()
    assert nominal["arrived"] and nominal["arrival_time_s"] < 10.0
    assert not low["arrived"] or low["arrival_time_s"] > nominal["arrival_time_s"]


def test_arrival_converges_with_the_step() -> None:
    coarse, fine = _run(dt_s=0.01), _run(dt_s=0.002)
    assert coarse["arrival_time_s"] == pytest.approx(fine["arrival_time_s"], abs=0.05)


def test_tissue_drag_sets_the_pace() -> None:
    soft, stiff = _run(tissue_drag_n_s_m=400.0), _run(tissue_drag_n_s_m=1600.0)
    assert soft["peak_tissue_speed_mm_s"] > stiff["peak_tissue_speed_mm_s"]


def test_batch_of_sets_equals_single_runs() -> None:
    from pcnl_rig.model import batch_from_overrides

    base: ModelParams = preset("thesis")
    lengths = np.array([0.02, 0.08])
    batch = reach_target(batch_from_overrides(base, {"deflection.natural_length_m": lengths}))
    for i, length in enumerate(lengths):
        one = reach_target(base.model_copy(update={"deflection": base.deflection.model_copy(
            update={"natural_length_m": float(length)})}))
        for key in batch:
            assert batch[key][i] == one[key][0] or (np.isnan(batch[key][i]) and np.isnan(one[key][0]))


def test_no_target_pass_can_meet_a_near_axis_tip_between_6_4_and_8_6_s() -> None:
    # Why no controller or mechanics can give the thesis' 7.45 s with the modelled target motion (docs/model.md):
    # a tip within 4 mm of the axis (the deflections at 5 cm are ≤ 2 mm) is inside the 1 cm target only while the
    # centre passes within 14 mm of the axis, which it does near t = 6 s and 9 s, never in between.
    from pcnl_rig.model.batch import as_batch
    from pcnl_rig.model.target import TargetMotion

    p = preset("thesis")
    motion = TargetMotion(as_batch(p))
    reach = p.target.radius_m + 4e-3

    def off_axis(t: float) -> float:
        y, z = motion.centre(t)
        return float(np.hypot(y[0], z[0]))

    assert min(off_axis(t) for t in np.arange(6.4, 8.6, 1e-3)) > reach
    assert off_axis(6.0) < reach and off_axis(9.0) < reach     # the passes either side do come near


def test_the_runs_that_never_arrive_are_a_band_of_middle_angles() -> None:
    # docs/sensitivity.md: below ~20° the tip is slow enough for the target's pass at ~9 s, above ~50° fast enough
    # for the pass at ~6 s; in between it crosses the target's depth range between the two passes and goes on.
    from pcnl_rig.model import batch_from_overrides

    angles = np.array([0.0, 10.0, 30.0, 40.0, 70.0, 90.0])
    for length in (0.01, 0.08):
        out = reach_target(batch_from_overrides(preset("thesis"), {
            "deflection.force_angle_deg": angles, "deflection.natural_length_m": np.full(angles.size, length)}))
        assert out["arrived"].tolist() == [True, True, False, False, True, True], length
        late, early = out["arrival_time_s"][:2], out["arrival_time_s"][4:]
        assert np.all(late > 8.5) and np.all(early < 6.4)
        assert np.all(out["final_depth_mm"][2:4] == pytest.approx(80.0))   # pushed on to the safety limit
