"""`pcnl-rig check`: the preflight of a rig — every device reached and questioned, nothing moved (issue 31).

One line per check with its status (ok / warn / fail) and, when not ok, the fix; ``--json`` prints the same as one
JSON object.  Exit code 0 when nothing failed (warnings allowed), 3 when a check failed, 2 for a bad rig file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pcnl_rig.experiment.preflight import Preflight


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "check", help="preflight a rig: controller, RTDE, FT300 and limits checked, nothing moved",
        description="Check a rig before a run, moving nothing: the controller's dashboard (reachable, version, "
                    "remote control, robot mode, safety, program), RTDE (reachable, protocol, the control program's "
                    "input registers free), the FT300 (reachable, identity, stream rate over 1 s, reading at rest) "
                    "and the rig file's workspace against the UR5's reach.  Each check prints ok, warn or fail, and "
                    "the fix when not ok.  Exit code 0 when none failed, 3 when one did, 2 for a bad rig file.",
    )
    p.add_argument("--rig", type=Path, required=True, metavar="RIG.toml", help="the rig file")
    p.add_argument("--json", action="store_true", help="print the checks as JSON")
    p.add_argument("--timeout", type=float, default=3.0, metavar="S",
                   help="the longest any one connection or reply may take (default 3 s)")
    p.set_defaults(func=run_check)


def run_check(args: argparse.Namespace) -> int:
    from pcnl_rig.config import load_rig
    from pcnl_rig.errors import ConfigError, ExitCode
    from pcnl_rig.experiment.preflight import run_preflight

    if not 0 < args.timeout <= 60:
        raise ConfigError(f"--timeout {args.timeout}: allowed 0 < S ≤ 60")
    rig = load_rig(args.rig)  # a bad rig file raises ConfigError: exit code 2, nothing contacted
    result = run_preflight(rig, timeout_s=args.timeout)
    code = ExitCode.OK if result.ok else ExitCode.DEVICE
    print(render_json(result, int(code)) if args.json else render_text(result))
    return int(code)


def render_text(result: Preflight) -> str:
    """One line per check, the fix indented under a check that is not ok, then a summary line."""
    from pcnl_rig.experiment.preflight import Status

    width = max((len(c.name) for c in result.checks), default=0)
    lines = [f"preflight of rig {result.rig!r} (nothing moves)"]
    for c in result.checks:
        lines.append(f"{c.status.value.upper():<4}  {c.device:<6}  {c.name:<{width}}  {c.detail}")
        if c.status is not Status.OK and c.fix:
            lines.append(f"{'':<4}  {'':<6}  {'':<{width}}  fix: {c.fix}")
    counts = {s: sum(c.status is s for c in result.checks) for s in Status}
    verdict = "ready" if result.ok else "NOT ready"
    lines.append(f"{verdict}: {counts[Status.OK]} ok, {counts[Status.WARN]} warn, {counts[Status.FAIL]} fail")
    return "\n".join(lines)


def render_json(result: Preflight, exit_code: int) -> str:
    return json.dumps({"rig": result.rig, "ok": result.ok, "exit_code": exit_code,
                       "checks": [c.as_dict() for c in result.checks]}, ensure_ascii=False)
