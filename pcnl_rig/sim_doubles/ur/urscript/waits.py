"""What a URScript thread waits for between control cycles: the values builtins yield and the runtime checks.

Its own module because both sides need them: ``builtins.py`` yields them, ``runtime.py`` schedules on them (and
imports the builtins, through the compiler).
"""

from __future__ import annotations

from typing import Protocol

from pcnl_rig.sim_doubles.ur.arm import SimArm


class OnArm(Protocol):
    """What a wait reads: the program's simulated arm (a :class:`~.runtime.ScriptProgram`)."""

    @property
    def arm(self) -> SimArm: ...


class Wait:
    """What a thread waits for; ready is checked once per cycle before the thread would run."""

    __slots__ = ()

    def ready(self, rt: OnArm) -> bool:
        return True


class Sync(Wait):
    """``sync()`` and pre-emption: the rest of this cycle."""

    __slots__ = ()


SYNC = Sync()
PREEMPTED = Sync()


class Until(Wait):
    __slots__ = ("t",)

    def __init__(self, t: float) -> None:
        self.t = t

    def ready(self, rt: OnArm) -> bool:
        return rt.arm.t >= self.t - 1e-9


class MotionDone(Wait):
    """Until the segment has been run to its end (or replaced by another command)."""

    __slots__ = ("seg",)

    def __init__(self, seg: object) -> None:
        self.seg = seg

    def ready(self, rt: OnArm) -> bool:
        return rt.arm.segment is not self.seg


class RampDone(Wait):
    """``speedl``/``speedj`` without ``t``: until the commanded speed is reached."""

    __slots__ = ("seg", "t")

    def __init__(self, seg: object, t: float) -> None:
        self.seg = seg
        self.t = t

    def ready(self, rt: OnArm) -> bool:
        return rt.arm.segment is not self.seg or rt.arm.t >= self.t - 1e-9


class Sampled(Wait):
    """Until the motion has been sampled up to controller time ``t`` (``servoj``: its target reached)."""

    __slots__ = ("t",)

    def __init__(self, t: float) -> None:
        self.t = t

    def ready(self, rt: OnArm) -> bool:
        return rt.arm.state_t >= self.t - 1e-9
