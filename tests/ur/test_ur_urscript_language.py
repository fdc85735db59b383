"""The double's URScript, one language feature at a time, executed on the simulated arm."""

from __future__ import annotations

import pytest
from urscript_helpers import run_to_end, start

from pcnl_rig.sim_doubles.ur.urscript import CompileError, compile_cached
from pcnl_rig.sim_doubles.ur.urscript.values import URPose


def test_arithmetic_precedence_and_number_types() -> None:
    g = run_to_end("""
        a = 1 + 2 * 3 - 4 / 2
        b = (1 + 2) * 3
        c = 7 % 3
        d = -2 * 3
        e = 2.5e-1 + .5
        f = 10 / 4
        h = 10 - 3 - 2
        i = 8 / 4 / 2
        j = 1 - 2 + 3
    """).g
    assert g["a"] == 5.0 and g["b"] == 9 and type(g["b"]) is int and g["c"] == 1 and g["d"] == -6
    assert g["e"] == 0.75 and g["f"] == 2.5
    # Operators of one level group from the left: (10 - 3) - 2, (8 / 4) / 2, (1 - 2) + 3.
    assert g["h"] == 5 and g["i"] == 1.0 and g["j"] == 2


def test_comparisons_booleans_and_strings() -> None:
    g = run_to_end("""
        a = 1 < 2 and not (3 == 4) or False
        b = 2 >= 3 or 1 != 1
        c = "ab" + "cd"
        d = c == "abcd"
        e = True and False
    """).g
    assert g["a"] is True and g["b"] is False and g["c"] == "abcd" and g["d"] is True and g["e"] is False


def test_lists_poses_indexing_and_assignment_into_them() -> None:
    g = run_to_end("""
        l = [1, 2, 3]
        l[1] = 5
        pp = p[0.1, 0, 0, 0, 0, 0]
        pp[2] = 0.3
        v = pp[2]
        copy = l
        copy[0] = 9
    """).g
    assert g["l"] == [1, 5, 3] and g["copy"] == [9, 5, 3]  # lists are values: the copy is its own
    assert isinstance(g["pp"], URPose) and g["pp"] == [0.1, 0.0, 0.3, 0.0, 0.0, 0.0] and g["v"] == 0.3


def test_p_is_a_pose_literal_or_a_variable() -> None:
    g = run_to_end("""
        def scale_pose(p, factor):
          p[0] = p[0] * factor
          return p
        end
        orig = p[1, 2, 3, 0, 0, 0]
        r = scale_pose(orig, 2)
    """).g
    assert g["r"] == [2.0, 2.0, 3.0, 0.0, 0.0, 0.0] and g["orig"][0] == 1.0


def test_if_elif_else_while_break_continue() -> None:
    g = run_to_end("""
        total = 0
        i = 0
        while True:
          i = i + 1
          if i > 9:
            break
          elif i % 2 == 0:
            continue
          else:
            total = total + i
          end
        end
    """).g
    assert g["total"] == 1 + 3 + 5 + 7 + 9 and g["i"] == 10


def test_a_chain_of_tests_against_numbers_picks_what_the_tests_in_order_pick() -> None:
    # ur_rtde's command dispatch: one variable against many numbers, first match wins, any value type.
    g = run_to_end("""
        def pick(x):
          if x == 1:
            return "one"
          elif x == 2.0:
            return "two"
          elif x == 1:
            return "again"
          elif x == 3:
            sync()
            return "three"
          else:
            return "other"
          end
        end
        def plain(x):
          if x == 5:
            return "five"
          elif x == 6:
            return "six"
          elif x == 5:
            return "again"
          end
          return "none"
        end
        def realtime(x):
          return x == 24 or x == 11 or x == 9.5
        end
        picks = [pick(1), pick(2), pick(1.0), pick(3), pick(7), pick(True), pick("1"), pick([1])]
        plains = [plain(5), plain(6.0), plain(7), plain("5")]
        rts = [realtime(11), realtime(9.5), realtime(10), realtime(11.0), realtime("11"), realtime(p[0, 0, 0, 0, 0, 0])]
    """).g
    assert g["picks"] == ["one", "two", "one", "three", "other", "one", "other", "other"]
    assert g["plains"] == ["five", "six", "none", "none"]
    assert g["rts"] == [True, True, False, True, False, False]


def test_functions_keyword_arguments_defaults_and_return() -> None:
    g = run_to_end("""
        def f(a, b=10, c=100):
          return a + b * 2 + c * 3
        end
        r1 = f(1)
        r2 = f(1, c=0)
        r3 = f(c=1, a=2, b=3)
    """).g
    assert (g["r1"], g["r2"], g["r3"]) == (321, 21, 11)


def test_scoping_globals_locals_and_free_names() -> None:
    g = run_to_end("""
        counter = 1
        def bump():
          counter = counter + 1
          local tmp = 5
          return tmp
        end
        def shadow():
          local counter = 50
          return counter
        end
        def inner():
          global made_here = 7
          only_local = 3
          return only_local
        end
        a = bump()
        b = shadow()
        c = inner()
    """).g
    assert g["counter"] == 2 and g["a"] == 5 and g["b"] == 50 and g["made_here"] == 7 and g["c"] == 3
    assert "tmp" not in g and "only_local" not in g


def test_ur_rtde_placeholder_layout_two_statements_on_a_line() -> None:
    g = run_to_end("global reg = # offset\n0    global other = reg + 2\nx = [1,\n  2]").g
    assert g["reg"] == 0 and g["other"] == 2 and g["x"] == [1, 2]


def test_threads_run_in_the_same_cycle_and_are_scheduled_each_cycle() -> None:
    run = start("""
        log = 0
        thread t():
          while True:
            log = log * 10 + 2
            sync()
          end
        end
        log = 1
        h = run t()
        log = log * 10 + 3
        sync()
        log = log * 10 + 4
        sync()
        kill h
    """)
    run.until_done()
    # Cycle 1: main runs to its sync (1, then 3), then the new thread (2); cycle 2: main (4) then the thread (2).
    assert run.g["log"] == 13242


def test_kill_join_and_critical_sections() -> None:
    run = run_to_end("""
        counter = 0
        done = False
        thread count():
          while True:
            enter_critical
            counter = counter + 1
            exit_critical
            sync()
          end
        end
        thread short():
          sleep(0.01)
          done = True
        end
        h = run count()
        sleep(0.02)
        kill h
        c1 = counter
        sleep(0.02)
        c2 = counter
        w = run short()
        join w
        joined = done
    """)
    g = run.g
    assert g["c1"] == g["c2"] and 9 <= g["c1"] <= 11 and g["joined"] is True


def test_a_long_loop_is_preempted_not_stopped() -> None:
    run = start("""
        n = 0
        while n < 3500:
          n = n + 1
        end
    """)
    cycles = run.until_done()
    assert run.g["n"] == 3500 and cycles == 4 and not run.errors  # 1000 loop turns per cycle


def test_halt_ends_the_program() -> None:
    run = run_to_end("""
        a = 1
        halt
        a = 2
    """)
    assert run.g["a"] == 1 and not run.errors


def test_a_secondary_program_runs_beside_the_program_and_may_not_move() -> None:
    main = start("""
        while True:
          sync()
        end
    """)
    sec = start("write_output_integer_register(30, 7)", arm=main.arm, kind="sec")
    main.step(2)
    assert main.arm.output_ints[30] == 7 and main.arm.program is main.program and not sec.errors
    moving = start("movel(p[0.4, -0.1, 0.25, 3.14159, 0, 0])", arm=main.arm, kind="sec")
    main.step(2)
    assert "Runtime is too much behind" in str(moving.errors[0]) and main.arm.program is main.program
    assert not main.arm.moving


def test_a_new_program_replaces_the_running_one_and_stops_its_motion() -> None:
    run = start("movel(p[0.4, -0.1, 0.1, 3.14159, 0, 0], a=1.0, v=0.2)")
    run.step(100)
    assert run.arm.moving and run.arm.speed[2] < -0.1
    start("textmsg(1)", arm=run.arm)
    assert run.arm.program is not run.program
    run.step(200)
    assert not run.arm.moving and not any(run.arm.speed)


@pytest.mark.parametrize(("source", "message"), [
    ("x = (1 +)\n", "syntax error: unexpected ')'"),
    ("x = y\n", "unknown variable 'y'"),
    ("foo(1)\n", "unknown function foo()"),
    ("movec(p[0,0,0,0,0,0], p[0,0,0,0,0,0])\n", "movec() is a URScript function the simulated controller"),
    ("textmsg()\n", "textmsg() is missing argument s1"),
    ("sqrt(1, 2)\n", "sqrt() takes at most 1 argument, 2 given"),
    ("movel(p[0,0,0,0,0,0], speed=1)\n", "movel() has no argument 'speed'"),
    ("break\n", "'break' outside a loop"),
    ("run nothing()\n", "no thread named 'nothing'"),
    ("x = p[1, 2]\n", "a pose has 6 elements"),
])
def test_compile_errors_name_what_is_wrong(source: str, message: str) -> None:
    with pytest.raises(CompileError, match=None) as err:
        compile_cached(f"def bad():\n  {source}end\n")
    assert message in str(err.value) and err.value.line == 2


@pytest.mark.parametrize(("body", "message"), [
    ("x = [1, 2]\ny = x[2]", "index 2 out of range"),
    ("x = 1 / 0", "division by zero"),
    ("x = [1] + [2]", "cannot apply '+' to list and list"),
    ("if 1:\n  x = 2\nend", "expected a boolean"),
    ("thread t():\n  x = 1\nend\nh = run t()\nsync()\nkill h", "kill: thread 't' has already finished"),
    ("while True:\n  x = 1\nend", "Runtime is too much behind"),
    ("write_output_integer_register(48, 1)", "register 48 outside 0 to 47"),
    ("def f():\n  return x\nend\ny = f()\nx = 1", "used before it is assigned"),
])
def test_runtime_errors_stop_the_program_with_the_line(body: str, message: str) -> None:
    run = start(body)
    run.until_done()
    assert len(run.errors) == 1 and message in str(run.errors[0]), run.errors
    assert run.errors[0].line > 1


def test_a_thread_may_kill_itself_and_its_children() -> None:
    run = run_to_end("""
        ticks = 0
        thread child():
          while True:
            ticks = ticks + 1
            sync()
          end
        end
        thread parent():
          global me
          c = run child()
          sleep(0.01)
          kill me
          ticks = -100
        end
        me = run parent()
        sleep(0.05)
        after = ticks
    """)
    assert not run.errors and 4 <= run.g["after"] <= 6  # the child died with its parent; the parent never went on
