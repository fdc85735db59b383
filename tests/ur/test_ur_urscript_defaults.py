"""The double's motion builtins use the URScript manual's defaults when a program leaves ``a`` and ``v`` out (a
program of another tool may rely on them; ours always passes both)."""

from __future__ import annotations

import pytest
from urscript_helpers import start

from pcnl_rig.drivers.ur.motion_timing import trapezoid_duration

#: The manual's defaults: movel a = 1.2 m/s², v = 0.25 m/s.
MOVEL_A, MOVEL_V = 1.2, 0.25


@pytest.mark.parametrize("length_m", [0.05, 0.2])
def test_movel_without_a_and_v_moves_with_the_manuals_defaults(length_m: float) -> None:
    run = start(f"""
        target = pose_trans(get_actual_tcp_pose(), p[0, 0, {length_m!r}, 0, 0, 0])
        movel(target)
    """)
    cycles = run.until_done()
    assert abs(cycles - trapezoid_duration(length_m, MOVEL_V, MOVEL_A) * 500) <= 2
