"""Pure numerics: UR5 kinematics and the double's motion profiles."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pcnl_rig.drivers.ur.kinematics import UR5_HOME_Q, UR5Kinematics, fast_rotvec, pose_to_matrix
from pcnl_rig.drivers.ur.motion_timing import motion_timeout, trapezoid_duration
from pcnl_rig.errors import RigError
from pcnl_rig.records import Pose
from pcnl_rig.sim_doubles.ur.motion import Trapezoid, VelocityRamp


def test_home_forward_kinematics_of_the_ur5() -> None:
    # At q = 0 the UR5 lies stretched along -x: flange at x = a2 + a3, y = -(d4 + d6), z = d1 - d5.
    fk = UR5Kinematics().forward((0.0,) * 6)
    assert np.allclose(fk.position, [-0.81725, -0.19145, -0.005491], atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-0.6, 0.6), min_size=6, max_size=6))
@example([-0.5625, -0.59375, -0.59375, -0.5, 0.0, 0.0])  # a stretched arm where a plain damped Newton step stalled
def test_inverse_undoes_forward_near_home(dq: list[float]) -> None:
    kin = UR5Kinematics((0.0, 0.0, 0.262, 0.0, 0.0, 0.0))
    q = tuple(h + d for h, d in zip(UR5_HOME_Q, dq, strict=True))
    pose = kin.forward(q)
    q2 = kin.inverse(pose, UR5_HOME_Q)
    assert np.allclose(pose_to_matrix(kin.forward(q2)), pose_to_matrix(pose), atol=1e-8)


def test_unreachable_pose_is_an_error() -> None:
    with pytest.raises(RigError, match="out of reach"):
        UR5Kinematics().inverse(Pose(2.0, 0.0, 0.0, 0.0, 0.0, 0.0))


@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3), st.floats(0, np.pi))
def test_fast_rotvec_matches_scipy(axis: list[float], angle: float) -> None:
    a = np.asarray(axis)
    if np.linalg.norm(a) < 1e-3:
        return
    m = Rotation.from_rotvec(a / np.linalg.norm(a) * angle).as_matrix()
    assert np.allclose(Rotation.from_rotvec(fast_rotvec(m)).as_matrix(), m, atol=1e-9)


@given(st.floats(1e-4, 0.5), st.floats(1e-3, 0.5), st.floats(0.05, 5.0), st.floats(0, 0.5))
def test_trapezoid_reaches_the_end_within_limits(length: float, v: float, a: float, v0: float) -> None:
    p = Trapezoid(length, v, a, v0)
    ts = np.linspace(0, p.duration, 200)
    s = np.array([p.at(t)[0] for t in ts])
    sd = np.array([p.at(t)[1] for t in ts])
    assert p.at(p.duration + 1e-6) == (length, 0.0)
    assert np.all(np.diff(s) >= -1e-12)  # never backs up
    assert sd.max() <= max(v, v0) + 1e-9
    if v0 == 0:
        assert p.duration == pytest.approx(trapezoid_duration(length, v, a), rel=1e-9)
        assert motion_timeout(length, v, a) > p.duration


def test_stop_ramp_decelerates_at_the_commanded_rate() -> None:
    ramp = VelocityRamp(np.zeros(3), np.eye(3), np.array([0.05, 0, 0, 0, 0, 0]), np.zeros(6), 2.0)
    assert ramp.duration == pytest.approx(0.025)
    end = ramp.sample(1.0)
    assert end.done and end.position[0] == pytest.approx(0.05**2 / (2 * 2.0))
