"""`pcnl-rig model`: the lumped-parameter needle–tissue model (reproduce the thesis, simulate one insertion)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "model",
        help="the needle-tissue model: reproduce the thesis, simulate an insertion",
        description="The lumped-parameter needle-tissue model.",
    )
    msub = p.add_subparsers(dest="model_command", metavar="SUBCOMMAND", required=True)
    rep = msub.add_parser("reproduce", help="run the thesis' scenarios and compare with its numbers",
                          description="Run the thesis' scenarios and print thesis value, model value and ratio, row "
                                      "by row. Exit code 1 if a row misses its criterion.")
    _add_params_args(rep, default_preset="thesis")
    rep.add_argument("--json", action="store_true", help="print the rows as JSON")
    rep.add_argument("--markdown", action="store_true", help="print the rows as a Markdown table (docs/model.md)")
    rep.set_defaults(func=_reproduce)
    sim = msub.add_parser("simulate", help="simulate one constant-speed insertion",
                          description="Simulate one constant-speed insertion; print a summary and write a "
                                      "force-versus-depth plot (PNG) and the time series (CSV).")
    _add_params_args(sim, default_preset="gel10")
    sim.add_argument("--speed", type=float, default=20.0, help="insertion speed, mm/s (default 20)")
    sim.add_argument("--depth", type=float, default=50.0, help="final tip depth below the surface, mm (default 50)")
    sim.add_argument("--accel", type=float, default=1000.0, help="acceleration, mm/s² (default 1000)")
    sim.add_argument("--standoff", type=float, default=5.0, help="start above the surface, mm (default 5)")
    sim.add_argument("--dwell", type=float, default=0.0, help="dwell at depth, s (default 0)")
    sim.add_argument("--retract", action="store_true", help="retract to the stand-off after the dwell")
    sim.add_argument("--dt", type=float, default=1e-3, help="time step, s (default 0.001)")
    sim.add_argument("--out", type=Path, default=None,
                     help="output path prefix (default ./model_<preset>_<speed>mms_<depth>mm); .csv and .png added")
    sim.add_argument("--no-plot", action="store_true", help="write only the CSV")
    sim.set_defaults(func=_simulate)


def _add_params_args(p: argparse.ArgumentParser, default_preset: str) -> None:
    group = p.add_mutually_exclusive_group()
    group.add_argument("--preset", default=None, help=f"parameter preset (default {default_preset}): "
                                                      "thesis, gel10, kidney")
    group.add_argument("--params", type=Path, default=None, help="a parameter TOML file (e.g. a fitted set)")
    p.set_defaults(default_preset=default_preset)


def _load(args: argparse.Namespace) -> Any:
    from pcnl_rig.model import model_params

    return model_params(args.params if args.params is not None else args.preset or args.default_preset)


def _fmt(value: float) -> str:
    if not math.isfinite(value):
        return "—"
    return f"{value:.4g}"


def _reproduce(args: argparse.Namespace) -> int:
    from pcnl_rig.model.reproduce import reproduce, rows_markdown, rows_ok

    rows = reproduce(_load(args))
    if args.markdown:
        print(rows_markdown(rows), end="")
    elif args.json:
        # Strict JSON: a value the model could not produce (NaN) is written as null.
        clean = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.as_dict().items()}
                 for r in rows]
        print(json.dumps(clean, indent=2, allow_nan=False))
    else:
        from rich.console import Console
        from rich.table import Table

        table = Table(title="pcnl-rig model reproduce: thesis vs model")
        for col in ("scenario", "quantity", "condition", "unit", "thesis", "model", "ratio", "criterion", "ok"):
            table.add_column(col, justify="right" if col in ("thesis", "model", "ratio") else "left")
        for r in rows:
            table.add_row(r.scenario, r.quantity, r.condition, r.unit, _fmt(r.thesis), _fmt(r.model), _fmt(r.ratio),
                          r.criterion, "yes" if r.ok else "[bold red]NO[/]")
        Console(width=160).print(table)
    return 0 if rows_ok(rows) else 1


def _simulate(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from pcnl_rig.errors import ConfigError
    from pcnl_rig.model import simulate_insertion

    params = _load(args)
    t0 = time.perf_counter()
    res = simulate_insertion(params, args.speed, args.depth, accel_mm_s2=args.accel, dwell_s=args.dwell,
                             retract=args.retract, standoff_mm=args.standoff, dt_s=args.dt)
    wall = time.perf_counter() - t0
    name = params.name
    prefix = args.out if args.out is not None else Path(f"model_{name}_{args.speed:g}mms_{args.depth:g}mm")
    csv_path = prefix.with_name(prefix.name + ".csv")
    png_path = prefix.with_name(prefix.name + ".png")
    frame = res.to_frame(0)
    try:
        csv_path.parent.mkdir(parents=True, exist_ok=True)
        frame.to_csv(csv_path, index=False)
        if not args.no_plot:
            _plot(frame, png_path, f"{name}: {args.speed:g} mm/s to {args.depth:g} mm")
    except OSError as err:
        raise ConfigError(f"cannot write the outputs at {prefix}: {err.strerror}") from err
    f = res.axial_force_n[0]
    i_peak = int(np.argmax(f))
    print(f"parameter set     {name}")
    print(f"insertion         {args.speed:g} mm/s to {args.depth:g} mm (stand-off {args.standoff:g} mm, "
          f"dwell {args.dwell:g} s{', retract' if args.retract else ''})")
    print(f"simulated         {res.t_s[-1]:.3f} s in {wall * 1e3:.1f} ms wall ({res.t_s.size} steps)")
    print(f"peak axial force  {f[i_peak]:.3f} N at {res.tip_depth_mm[0, i_peak]:.2f} mm")
    for k, layer in enumerate(params.tissue.layers):
        if res.punctured[0, k]:
            print(f"puncture          {layer.name}: at {res.puncture_depth_mm[0, k]:.2f} mm, "
                  f"{res.puncture_force_n[0, k]:.3f} N, t = {res.puncture_time_s[0, k]:.3f} s")
        else:
            print(f"puncture          {layer.name}: not punctured")
    print(f"surface give      {res.surface_displacement_mm[0].max():.3f} mm (largest)")
    print(f"force at the end  {f[-1]:.3f} N")
    print(f"wrote             {csv_path}" + ("" if args.no_plot else f", {png_path}"))
    return 0


def _plot(frame: Any, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    ax.plot(frame["tip_depth_mm"], frame["axial_force_n"], lw=1.2, label="axial force at the base")
    ax.plot(frame["tip_depth_mm"], frame["shaft_friction_n"], lw=0.8, ls="--", label="shaft friction")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.axvline(0.0, color="0.6", lw=0.6, ls=":")
    ax.set_xlabel("tip depth below the surface (mm)")
    ax.set_ylabel("force (N, + resists insertion)")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
