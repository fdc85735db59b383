"""`pcnl-rig demo`: the thesis' 20 mm/s depth series on the embedded simulated rig, and its report.

It runs exactly what a lab run runs — :func:`~pcnl_rig.experiment.session.run_protocol` with the production UR5 and
FT300 drivers, the runner, the safety monitors and the recorder — against the wire-level doubles (a UR controller on
local TCP ports and an FT300 on a pseudo-terminal), whose gel scene is built from the protocol's own entry sites.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from pcnl_rig.experiment.progress import ProgressSink
from pcnl_rig.experiment.protocol import load_protocol
from pcnl_rig.experiment.report import write_series_report
from pcnl_rig.experiment.results import SeriesResult
from pcnl_rig.experiment.session import ModelSpec, Notify, run_protocol
from pcnl_rig.model.presets import model_params
from pcnl_rig.recording.live import LiveOptions
from pcnl_rig.resources import resolve_shipped
from pcnl_rig.sim_doubles.simrig import SimRig
from pcnl_rig.sim_doubles.world import GelScene

#: The demo's series: the shipped protocol, from the package's data (a wheel installed anywhere has it).
DEMO_PROTOCOL = resolve_shipped("thesis-depth-series", "protocol")


@dataclass(frozen=True, slots=True)
class DemoResult:
    """The series and where its report is."""

    series: SeriesResult
    report: Path
    elapsed_s: float


def _ignore(_: str) -> None:
    """The demo's protocols are templates (``batch = "EDIT-ME"``): their placeholder warnings are not news."""


def run_demo(out_dir: Path, *, protocol_path: Path = DEMO_PROTOCOL, model: ModelSpec = "gel10", seed: int = 0,
             progress: ProgressSink | None = None, live: LiveOptions | None = None,
             notify: Notify = _ignore) -> DemoResult:
    """Start the doubles with gel under the protocol's sites, run the protocol on them, write the report.

    :raises RigError: the protocol is invalid, or the simulated rig failed (recorded in the series file).
    """
    t0 = time.monotonic()
    protocol = load_protocol(protocol_path)  # refuse a bad file before starting anything (rig checks follow)
    params = model_params(model)
    with SimRig(GelScene.from_sites([s.surface for s in protocol.sites]), params=params, seed=seed) as sim:
        # The simulated rig's file: its stream timing allows for a shared machine (see SimRig).
        result = run_protocol(protocol_path, sim, out_dir=out_dir, operator="demo (simulated rig)",
                              notes="pcnl-rig demo", model=model, progress=progress,
                              series_name=f"demo_{protocol.name}", info={"seed": seed}, live=live, notify=notify)
    report = write_series_report(result, params, result.out_dir / "report")
    return DemoResult(result, report, time.monotonic() - t0)
