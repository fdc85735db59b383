"""`pcnl-rig inspect`: summarise a recorded run (topics, counts, rates, duration, status, gaps)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pcnl_rig.recording.summary import RunSummary

#: Gaps listed per topic in the table (all of them are in --json).
_MAX_GAPS_SHOWN = 5


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "inspect",
        help="summarise a recorded run (topics, counts, rates, status, gaps)",
        description="Summarise a recorded run: topics, message counts, rates, duration, run status (success / "
                    "abort / fail / crashed) and any gaps in a periodic stream.  Crashed files are read by a "
                    "linear scan.",
    )
    p.add_argument("run", type=Path, metavar="RUN.mcap", help="the recording")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run_inspect)


def run_inspect(args: argparse.Namespace) -> int:
    from pcnl_rig.logsetup import stderr_console
    from pcnl_rig.recording.recovery import recover_before_reading
    from pcnl_rig.recording.summary import summarize

    recover_before_reading(args.run, lambda note: stderr_console.print(note, highlight=False, markup=False))
    summary = summarize(args.run)
    if args.json:
        sys.stdout.write(json.dumps(summary.as_dict(), indent=2, default=str) + "\n")
    else:
        _print_summary(summary)
    return 0


def _print_summary(s: RunSummary) -> None:
    from rich.console import Console
    from rich.table import Table

    # A pipe gets a wide table rather than rich's 80-column default, so topic names are not cut.
    console = Console(width=None if sys.stdout.isatty() else 160)
    start = s.run_start
    colour = {"success": "green", "abort": "yellow", "fail": "red", "crashed": "bold red"}.get(s.status, "white")
    console.print(f"[bold]{s.path}[/]  ({s.file_size / 1e6:.2f} MB)")
    reason = (s.run_stop or {}).get("reason", "")
    console.print(f"status: [{colour}]{s.status}[/]" + (f" — {reason}" if reason else ""))
    for key in ("run_id", "operator", "protocol", "protocol_name", "protocol_hash", "rig", "gel_batch"):
        if key in start:
            console.print(f"{key}: {start[key]}", highlight=False)
    console.print(f"duration: {s.duration_s:.3f} s")
    if s.crashed:
        console.print(f"[bold red]crashed:[/] {s.recovery_note}", highlight=False)
    for line in _figure_lines(s.run_stop or {}):
        console.print(line, highlight=False)
    if s.run_stop and s.run_stop.get("dropped_total"):
        console.print(f"[yellow]dropped by the recorder:[/] {s.run_stop.get('dropped')}")
    table = Table(show_header=True, header_style="bold")
    for col in ("topic", "schema", "count", "rate (Hz)", "first (s)", "last (s)", "gaps"):
        table.add_column(col, justify="right" if col not in ("topic", "schema", "gaps") else "left")
    for ts in s.topics:
        count = str(ts.count)
        if ts.expected_count is not None and ts.expected_count != ts.count:
            count += f" (run_stop: {ts.expected_count})"
        gaps = ", ".join(f"{g0:.3f}+{gl:.3f}s" for g0, gl in ts.gaps[:_MAX_GAPS_SHOWN])
        if len(ts.gaps) > _MAX_GAPS_SHOWN:
            gaps += f" … ({len(ts.gaps)} in all)"
        table.add_row(ts.topic, ts.schema, count, f"{ts.rate_hz:.1f}" if ts.rate_hz else "-",
                      f"{ts.first_s:.3f}" if ts.first_s is not None else "-",
                      f"{ts.last_s:.3f}" if ts.last_s is not None else "-", gaps or "none")
    console.print(table)
    if s.attachments:
        console.print("attachments: " + ", ".join(s.attachments), highlight=False)


def _figure_lines(stop: dict[str, object]) -> list[str]:
    """The trial's headline figures as its run summary and ``index.csv`` give them (from ``run_stop``)."""
    def num(key: str, digits: int = 2) -> str | None:
        v = stop.get(key)
        return f"{v:.{digits}f}" if isinstance(v, int | float) and v == v else None  # NaN is not a figure

    lines = []
    peak, model = num("peak_force_n"), num("model_peak_n")
    if peak is not None:
        at = num("peak_depth_mm", 1)
        text = f"peak force: {peak} N" + (f" at {at} mm" if at else "")
        if model is not None:
            lo, hi = num("model_peak_low_n"), num("model_peak_high_n")
            text += f"; model {model} N (95 % of the sensor's noise draws: {lo}–{hi} N; the same smoothing)"
        lines.append(text)
    depths = stop.get("puncture_depths_mm")
    if depths:
        lines.append(f"punctures at: {depths} mm")
    elif stop.get("puncture_detectable") == "no":
        lines.append(f"punctures: none found; the model's drop is below what the sensor resolves at this speed and "
                     f"noise (smallest detectable drop {num('detectable_drop_n')} N)")
    steady = num("steady_mean_force_n")
    if steady is not None:
        lines.append(f"steady-phase mean force: {steady} N")
    return lines
