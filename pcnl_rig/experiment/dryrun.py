"""The dry run: print the plan (trials, phases, targets, durations, predicted peak forces) and its limit checks."""

from __future__ import annotations

from rich import box
from rich.console import Console, Group
from rich.table import Table
from rich.text import Text

from pcnl_rig.config import RigConfig
from pcnl_rig.errors import ConfigError
from pcnl_rig.experiment.plan import Plan
from pcnl_rig.sim_doubles.world import GelScene


def _fmt_duration(seconds: float) -> str:
    m, s = divmod(seconds, 60.0)
    return f"{int(m)} min {s:04.1f} s" if m else f"{s:.1f} s"


def trials_table(plan: Plan) -> Table:
    """One row per trial: site, speed, depth, duration, predicted peak force."""
    title = f"{plan.protocol.name}: {len(plan.trials)} trial(s), about {_fmt_duration(plan.duration_s)}"
    table = Table(box=box.SIMPLE_HEAD, title=title)
    for col in ("trial", "site", "speed mm/s", "depth mm", "repeat", "duration", "predicted peak N"):
        table.add_column(col, justify="right" if col not in ("site",) else "left")
    for t in plan.trials:
        peak = "—" if t.predicted_peak_n is None else f"{t.predicted_peak_n:.2f}"
        table.add_row(str(t.index), t.site.name, f"{t.speed_mm_s:g}", f"{t.depth_mm:g}", str(t.repeat),
                      _fmt_duration(t.duration_s), peak)
    return table


def phases_table(plan: Plan) -> Table:
    """Every phase of every trial: target, speed, distance, duration."""
    table = Table(box=box.SIMPLE_HEAD, title="phases")
    for col in ("trial", "phase", "target x y z (m)", "depth mm", "mm/s", "dist mm", "duration"):
        table.add_column(col, justify="left" if col in ("phase", "target x y z (m)") else "right", no_wrap=True)
    for t in plan.trials:
        for ph in t.phases:
            target = "" if ph.target is None else f"{ph.target.x:.3f} {ph.target.y:.3f} {ph.target.z:.3f}"
            table.add_row(str(t.index), ph.name, target, f"{ph.end_depth_mm:.1f}",
                          f"{ph.speed_mm_s:g}" if ph.moves else "", f"{ph.distance_mm:.1f}" if ph.moves else "",
                          _fmt_duration(ph.duration_s))
    return table


def checks_summary(plan: Plan) -> Text:
    """One line per failed check, or a single line saying every target is within limits."""
    n = len(plan.checks)
    failed = plan.failed_checks(blocking=True)
    warnings = plan.failed_checks(blocking=False)
    text = Text()
    if not failed:
        text.append(f"limit checks: all {n} targets within limits", style="bold green")
    for c in failed:
        text.append(f"\nLIMIT  trial {c.trial} {c.phase}: {c.what} = {c.value:g} (allowed {c.limit})", style="bold red")
    for c in warnings:
        text.append(f"\nWARNING trial {c.trial}: {c.what} = {c.value:.2f} would trip the force limit ({c.limit})",
                    style="yellow")
    return text


def gel_note(plan: Plan, rig: RigConfig) -> Text | None:
    """Which trials' sites have no gel under them, when the rig file says where its gel is (``[[gel]]``: the simulated
    rig of ``pcnl-rig sim serve`` writes its scene there); None when it does not (on hardware only the run's
    no-contact check can tell)."""
    if rig.gel is None:
        return None
    scene = GelScene.from_config(rig.gel)
    bare = [t for t in plan.trials if scene.volume_under(t.site.surface, t.depth_mm) is None]
    if not bare:
        return Text(f"gel: every site has gel under it in the rig file's scene ({len(scene.volumes)} volumes)",
                    style="green")
    text = Text()
    for t in bare:
        x, y, z = t.site.surface
        text.append(f"NO GEL  trial {t.index} site {t.site.name} ({x:.3f}, {y:.3f}, {z:.3f}) m: no gel volume of the "
                    "rig file's scene lies under it; the trial will end as no_contact\n", style="yellow")
    text.rstrip()
    return text


def render_plan(plan: Plan, console: Console, phases: bool = True) -> None:
    """Print the whole plan and its checks: what ``pcnl-rig run --dry-run`` shows."""
    parts: list[Table | Text] = [trials_table(plan)]
    if phases:
        parts.append(phases_table(plan))
    parts.append(checks_summary(plan))
    console.print(Group(*parts))


def require_plan_ok(plan: Plan, source: str, *, since: Plan | None = None) -> None:
    """Refuse a plan with any target beyond a limit.

    :param since: an earlier version of the plan: only checks that it did not already fail count (a re-planned first
        travel is checked without re-judging what the caller already accepted).
    :raises ConfigError: listing every failed check.
    """
    known = {(c.trial, c.phase, c.what) for c in since.failed_checks(blocking=True)} if since is not None else set()
    failed = [c for c in plan.failed_checks(blocking=True) if (c.trial, c.phase, c.what) not in known]
    if failed:
        lines = [f"{source}: {len(failed)} target(s) beyond the limits"]
        lines += [f"  {source}: trial {c.trial} {c.phase}: {c.what} = {c.value:g} (allowed: {c.limit})"
                  for c in failed]
        raise ConfigError("\n".join(lines))
