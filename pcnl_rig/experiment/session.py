"""From a protocol file to a recorded series: the one path that ``pcnl-rig run``, ``pcnl-rig demo`` and the Python
API take (load and check the protocol, predict, plan, refuse a plan beyond the limits, run the :class:`Runner`).

Nothing here prints: the progress display is an injected :class:`ProgressSink`, and the summary is the caller's
(``pcnl_rig.commands.series_summary`` on the command line).
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from pcnl_rig.config import RigConfig, load_rig
from pcnl_rig.errors import ExitCode, exit_code_for_signal
from pcnl_rig.experiment.devices import connect_rig
from pcnl_rig.experiment.dryrun import require_plan_ok
from pcnl_rig.experiment.plan import Plan, build_plan
from pcnl_rig.experiment.predict import predict_peaks, trial_predictor
from pcnl_rig.experiment.progress import ProgressSink
from pcnl_rig.experiment.protocol import check_operator, load_and_check, placeholder_warnings, protocol_text
from pcnl_rig.experiment.results import SeriesResult
from pcnl_rig.experiment.run_metadata import RunInfo
from pcnl_rig.experiment.runner import Runner
from pcnl_rig.experiment.status import Status
from pcnl_rig.model.params import ModelParams
from pcnl_rig.model.presets import model_params
from pcnl_rig.paths import inside, path_component, writable_folder
from pcnl_rig.recording.live import LiveOptions, open_live_view
from pcnl_rig.recording.recovery import recover_folder
from pcnl_rig.records import Pose

if TYPE_CHECKING:
    from pcnl_rig.recording.rerun_sink import RerunSink

log = logging.getLogger(__name__)


class SimulatedRig(Protocol):
    """A running simulated rig (:class:`pcnl_rig.sim_doubles.SimRig`): its rig file and where its arm starts."""

    rig: RigConfig

    def home_pose(self) -> Pose: ...


#: Where a series runs: a rig file, its configuration, or a running simulated rig.
RigSpec = RigConfig | str | Path | SimulatedRig
#: The model: a preset name (``gel10``), a parameter file (``.toml``) or a parameter set.
ModelSpec = str | Path | ModelParams
#: Receives the lines an operator should read before a run (placeholder values, recovered files).
Notify = Callable[[str], None]


def series_dir(out_dir: Path, protocol_name: str) -> Path:
    """A new directory for one series: ``<out>/<UTC date-time>_<protocol>`` (never reused)."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    name = path_component(protocol_name)
    path = Path(out_dir) / f"{stamp}_{name}"
    n = 1
    while path.exists():
        n += 1
        path = Path(out_dir) / f"{stamp}_{name}_{n}"
    return inside(Path(out_dir), path)


def _rig_of(rig: RigSpec) -> tuple[RigConfig, Pose | None, str]:
    """The rig's configuration, the arm's known start (a simulated rig's home) and the rig file's path ("" none)."""
    if isinstance(rig, RigConfig):
        return rig, None, ""
    if isinstance(rig, str | Path):
        return load_rig(rig), None, str(rig)
    return rig.rig, rig.home_pose(), ""


def plan_protocol(protocol: str | Path, rig: RigSpec, *, model: ModelSpec = "gel10",
                  notify: Notify = log.warning) -> Plan:
    """Load ``protocol``, check it against the rig, predict each trial's peak force and lay out the plan: a dry run.

    Nothing connects and nothing moves; the plan's :attr:`~Plan.checks` say which targets are beyond a limit
    (:func:`run_protocol` refuses such a plan).

    :param notify: gets one line per template value left in the protocol (``batch = "EDIT-ME"``).
    :raises ConfigError: the protocol, the rig file or the model is invalid.
    """
    config, start, _ = _rig_of(rig)
    return _plan(protocol, config, start, model_params(model), notify)


def _plan(protocol: str | Path, config: RigConfig, start: Pose | None, params: ModelParams, notify: Notify) -> Plan:
    checked = load_and_check(protocol, config)
    for warning in placeholder_warnings(protocol):
        notify(f"warning: {warning}")
    return build_plan(checked, config, start=start, predicted_peaks=predict_peaks(checked, params))


def run_protocol(protocol: str | Path, rig: RigSpec, *, out_dir: str | Path = "runs", operator: str = "",
                 notes: str = "", model: ModelSpec = "gel10", progress: ProgressSink | None = None,
                 series_name: str | None = None, info: RunInfo | None = None, view: bool = False,
                 live: LiveOptions | None = None, notify: Notify = log.warning) -> SeriesResult:
    """Run ``protocol`` on ``rig`` and record it: one MCAP file per trial, ``index.csv`` and ``series.mcap`` in a
    new folder ``<out_dir>/<UTC time>_<series_name>``.

    :param rig: a rig file, its :class:`RigConfig`, or a running :class:`~pcnl_rig.sim_doubles.SimRig`.
    :param model: predicts each trial (recorded on ``/model/prediction``, used by the no-contact check).
    :param progress: shows the run as it goes (default: nothing shown).
    :param series_name: the folder's name after the time (default: the protocol's name).
    :param info: more facts to record in every file's ``run_start`` (e.g. a seed).
    :param view: stream the run to a rerun viewer; ``live``: serve it live (Foxglove, rerun).
    :param notify: gets the placeholder warnings and a line per crashed earlier recording in ``out_dir`` recovered.
    :raises ConfigError: the protocol, the rig file or the model is invalid, a target is beyond a limit, or the
        protocol's required metadata is missing — before anything connects.
    :raises RigError: a device could not be reached, or failed (recorded as ``fail`` in the series file first).
    """
    config, start, rig_path = _rig_of(rig)
    params = model_params(model)
    plan = _plan(protocol, config, start, params, notify)
    require_plan_ok(plan, str(protocol))
    check_operator(plan.protocol, operator, notes, str(protocol))
    writable_folder(Path(out_dir))  # before anything connects
    recover_folder(out_dir, notify)  # earlier runs' crashed files
    directory = series_dir(Path(out_dir), series_name or plan.protocol.name)
    run_info: RunInfo = {"operator": operator, "notes": notes, "protocol_path": str(protocol), "rig_path": rig_path,
                         "model": params.name if isinstance(model, ModelParams) else str(model),
                         "protocol_bytes": protocol_text(protocol), **(info or {})}
    sink = progress if progress is not None else ProgressSink()
    with contextlib.ExitStack() as stack:
        # One live view serves every trial's recording in turn; closed after the series.
        view_sink = stack.enter_context(_view_sink(directory)) if view else None
        view_sink = stack.enter_context(open_live_view(live, directory)) if live is not None else view_sink
        stack.enter_context(sink)
        runner = Runner(lambda: connect_rig(config), plan, directory, run_info, config=config, progress=sink,
                        view=view_sink, predictor=trial_predictor(plan.protocol, params))
        return runner.run()


def series_exit_code(result: SeriesResult) -> ExitCode:
    """The process exit code of a series (the same rule for ``run`` and ``demo``)."""
    if result.signal:
        return exit_code_for_signal(result.signal)
    return {Status.SUCCESS: ExitCode.OK, Status.NO_CONTACT: ExitCode.NO_CONTACT,
            Status.ABORT: ExitCode.SIGINT}.get(result.status, ExitCode.TRIAL_FAILED)


def _view_sink(directory: Path) -> RerunSink:
    """The live rerun view of ``--view``: a viewer where there is a display, else ``.rrd`` files in ``directory``."""
    from pcnl_rig.recording.rerun_sink import live_view  # imported here: rerun (~0.35 s) only for --view

    sink = live_view(directory / "view.mcap")
    if sink.save_path is not None:
        log.warning("no display for a live viewer: the rerun view is saved beside the recordings (%s); open it "
                    "with 'rerun FILE.rrd'", directory)
    return sink
