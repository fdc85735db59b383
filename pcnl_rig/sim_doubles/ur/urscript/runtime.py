"""The controller's execution model: URScript threads scheduled on the control cycle.

Each cycle every runnable thread runs until it reaches an instruction that takes physical time (``sync()``,
``sleep()``, a motion, ``join``) and yields what it waits for; threads started with ``run`` get their first slice in
the same cycle.  A thread that loops without taking physical time is pre-empted after :data:`LOOP_BUDGET` loop turns
in one cycle and resumed next cycle; after :data:`MAX_BEHIND_S` of controller time without physical time the
program stops with the controller's "runtime too much behind" error.

Motion is owned by the thread that commanded it.  When that thread stops waiting for it without a new command — it
was killed, or a speed or servo command's time ran out — the controller brings the arm to a stop, as UR's runtime
does when a frame passes without a motion command.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Generator
from typing import TYPE_CHECKING, Any

from pcnl_rig.drivers.ur.rtde_codec import LEVEL_ERROR
from pcnl_rig.sim_doubles.ur.motion import ServoJ
from pcnl_rig.sim_doubles.ur.urscript.compiler import CompiledProgram, Frame, FunctionDef
from pcnl_rig.sim_doubles.ur.urscript.errors import Halt, ScriptError, ScriptRuntimeError
from pcnl_rig.sim_doubles.ur.urscript.values import ThreadHandle
from pcnl_rig.sim_doubles.ur.urscript.waits import PREEMPTED, OnArm, Wait

if TYPE_CHECKING:
    from pcnl_rig.sim_doubles.ur.arm import SimArm

#: Loop turns a thread may make in one cycle before it is pre-empted until the next.
LOOP_BUDGET = 1000
#: Controller time a thread may compute without an instruction that takes physical time.
MAX_BEHIND_S = 0.1
#: In a critical section a thread is not pre-empted; past this many loop turns it has hung the controller.
CRITICAL_LIMIT = 20 * LOOP_BUDGET
TOO_MUCH_BEHIND = "Runtime is too much behind"


class Joined(Wait):
    __slots__ = ("thread",)

    def __init__(self, thread: ScriptThread) -> None:
        self.thread = thread

    def ready(self, rt: OnArm) -> bool:
        return self.thread.done


class ScriptThread:
    __slots__ = ("behind", "children", "critical", "done", "gen", "name", "wait")

    def __init__(self, name: str, gen: Generator[Any, None, Any]) -> None:
        self.name = name
        self.gen = gen
        self.wait: Wait | None = None
        self.done = False
        self.children: list[ScriptThread] = []
        self.critical = 0
        self.behind = 0


class _KilledSelf(BaseException):  # not an Exception: the blocks pass it through
    pass


class ScriptProgram:
    """A compiled program running on the simulated controller (the arm's :class:`~..arm.Program`).

    :param report: called with each error (compile errors are reported before a program exists).
    """

    def __init__(self, compiled: CompiledProgram, period_s: float,
                 report: Callable[[ScriptError], None] | None = None) -> None:
        self.compiled = compiled
        self.name = compiled.name
        self.secondary = compiled.secondary
        self.period = period_s
        self.report = report
        self.globals: dict[str, Any] = {}
        self.budget = LOOP_BUDGET
        self.steps = 0
        self.max_behind = max(1, round(MAX_BEHIND_S / period_s))
        self.main = ScriptThread(compiled.name, compiled.main(Frame(self.globals, self.globals, self)))
        self.threads = [self.main]
        self.current = self.main
        self.arm: SimArm = None  # type: ignore[assignment]  # set on each step
        self.rng = random.Random(0)
        #: The motion this program commanded: (segment, owning thread, the wait it blocks in, joint space?, decel).
        self.owned: tuple[object, ScriptThread, Wait, bool, float] | None = None
        self.error: ScriptError | None = None
        self.state: dict[str, Any] = {}

    # --- scheduling (called by the arm every cycle) ------------------------------------------------------------

    def step(self, arm: SimArm, t: float) -> bool:
        """Run one cycle of every runnable thread; False once the program has ended (or failed)."""
        self.arm = arm
        threads = self.threads
        i = 0
        try:
            while i < len(threads):
                th = threads[i]
                i += 1
                if th.done or (th.wait is not None and not th.wait.ready(self)):
                    continue
                if not self._run(th):
                    return False
        except Halt:
            self._end()
            return False
        except ScriptError as err:
            self.fail(err)
            return False
        if len(threads) > 8 and any(th.done for th in threads):
            self.threads = [th for th in threads if not th.done]
        self._check_owned_motion()
        if self.secondary:
            # A secondary program must finish within one controller step.
            self.fail(ScriptRuntimeError(TOO_MUCH_BEHIND))
            return False
        return True

    def _run(self, th: ScriptThread) -> bool:
        """Resume ``th`` until it waits; False when the program ends with it."""
        self.current = th
        self.steps = 0
        try:
            w = th.gen.send(None)
        except StopIteration:
            self._finish(th)
            if th is self.main:
                self._end()
                return False
            return True
        except _KilledSelf:
            return True
        if w is not PREEMPTED:
            th.behind = 0
        th.wait = w
        return True

    def preempt(self) -> Generator[Wait, None, None]:
        """End of a loop turn past the budget: give up the rest of this cycle."""
        th = self.current
        if th.critical > 0:
            if self.steps > CRITICAL_LIMIT:
                raise ScriptRuntimeError(f"{TOO_MUCH_BEHIND}: endless loop inside enter_critical")
            return
        if self.secondary:
            raise ScriptRuntimeError(TOO_MUCH_BEHIND)
        th.behind += 1
        if th.behind > self.max_behind:
            # Raised inside the loop, so the error names the loop's line.
            raise ScriptRuntimeError(f"{TOO_MUCH_BEHIND}: thread '{th.name}' ran "
                                     f"{self.max_behind * self.period * 1000:.0f} ms without sync(), sleep() or a "
                                     f"motion")
        yield PREEMPTED

    def _finish(self, th: ScriptThread) -> None:
        th.done = True
        for child in th.children:
            if not child.done:
                self._kill(child)

    def _end(self) -> None:
        for th in self.threads:
            if not th.done:
                self._kill(th)

    def fail(self, err: ScriptError) -> None:
        """Stop the program with ``err``, reported as the controller reports it."""
        self.error = err
        self._end()
        if self.report is not None:
            self.report(err)

    def _check_owned_motion(self) -> None:
        owned = self.owned
        if owned is None:
            return
        seg, th, wait, joint, decel = owned
        arm = self.arm
        if arm.segment is not seg:
            self.owned = None
        elif th.done or th.wait is not wait:
            # Nobody commands the arm any more (killed thread, speed command run out): the controller stops it.
            self.owned = None
            if isinstance(seg, ServoJ):  # at (or just short of) its last target: it stays there
                arm.segment = None
            elif joint:
                arm.stopj(decel)
            else:
                arm.stopl(decel)

    # --- what compiled code and builtins call ------------------------------------------------------------------

    def run_thread(self, fdef: FunctionDef) -> ThreadHandle:
        th = ScriptThread(fdef.name, fdef.body(Frame(self.globals, {}, self)))
        self.current.children.append(th)
        self.threads.append(th)
        return ThreadHandle(th)

    def kill(self, handle: object) -> None:
        if isinstance(handle, ThreadHandle):
            th = handle.thread
            if th.done:
                raise ScriptRuntimeError(f"kill: thread '{th.name}' has already finished")
            if th is self.current:
                self._kill(th)
                raise _KilledSelf
            self._kill(th)
        elif not (type(handle) is int and handle == 0):  # 0: "no thread", as programs initialise their handles
            raise ScriptRuntimeError(f"kill: {handle!r} is not a thread")

    def _kill(self, th: ScriptThread) -> None:
        th.done = True
        for child in th.children:
            if not child.done:
                self._kill(child)
        if th is not self.current:
            th.gen.close()

    def join(self, handle: object) -> Generator[Wait, None, None]:
        if not isinstance(handle, ThreadHandle):
            raise ScriptRuntimeError(f"join: {handle!r} is not a thread")
        if not handle.thread.done:
            yield Joined(handle.thread)

    def enter_critical(self) -> None:
        self.current.critical += 1

    def exit_critical(self) -> None:
        if self.current.critical > 0:
            self.current.critical -= 1

    def command_motion(self, seg: object, wait: Wait, joint: bool, decel: float) -> Generator[Wait, None, None]:
        """Block the current thread in ``wait`` while it owns motion ``seg``."""
        self.owned = (seg, self.current, wait, joint, decel)
        yield wait

    def may_move(self, what: str) -> None:
        """Refuse what takes physical time in a secondary program (the controller's wording)."""
        if self.secondary:
            raise ScriptRuntimeError(f"{TOO_MUCH_BEHIND}: {what} in a secondary program")

    def text(self, message: str) -> None:
        self.arm.robot_text(message)

    def say_error(self, message: str) -> None:
        self.arm.say(message, LEVEL_ERROR, "URScript")
