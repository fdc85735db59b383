"""Scale-out: the same study on a local Dask cluster (2 worker processes) gives exactly the local results."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pandas as pd
import pytest
from sweep_helpers import synthetic_spec

from pcnl_rig.analysis.sensitivity.execute import dask_client
from pcnl_rig.analysis.sensitivity.study import run_study
from pcnl_rig.errors import RigConnectionError

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def scheduler_address() -> Iterator[str]:
    # Worker processes (not threads), so every chunk really is pickled, shipped and run elsewhere.
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None,
                                  host="127.0.0.1") as cluster:
        yield cluster.scheduler_address


@pytest.mark.timeout(180)
def test_dask_run_is_identical_to_local_run(scheduler_address: str) -> None:
    spec = synthetic_spec(samples=40, seed=1234, chunk_size=6, sobol={"enabled": True, "base_samples": 16})
    local = run_study(spec)
    progress: list[int] = []
    with dask_client(scheduler_address) as client:
        remote = run_study(spec, client=client, on_progress=lambda done, total: progress.append(done))
        assert len(client.scheduler_info()["workers"]) == 2
    pd.testing.assert_frame_equal(local.samples, remote.samples)
    pd.testing.assert_frame_equal(local.outputs, remote.outputs)
    pd.testing.assert_frame_equal(local.measures, remote.measures)
    assert local.sobol is not None and remote.sobol is not None
    pd.testing.assert_frame_equal(local.sobol, remote.sobol)
    assert progress[-1] == 40 + 16 * 5
    assert remote.where.startswith("Dask at tcp://127.0.0.1")


def test_unreachable_scheduler_names_the_address() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nobody listens here once the socket is closed
    address = f"tcp://127.0.0.1:{port}"
    with pytest.raises(RigConnectionError, match=address), dask_client(address, timeout_s=2.0):
        pass


@pytest.mark.timeout(180)
def test_model_study_on_dask_matches_local(scheduler_address: str) -> None:
    from pathlib import Path

    from pcnl_rig.analysis.sensitivity import load_spec

    # The tissue study with Sobol on: two designs run back to back on the cluster, sharing the base parameters.
    spec = load_spec(Path(__file__).resolve().parents[2] / "sweeps" / "tissue.toml").with_overrides(
        samples=40, chunk_size=9, seed=77)
    spec = spec.model_copy(update={"sobol": spec.sobol.model_copy(update={"base_samples": 8})})
    local = run_study(spec)
    with dask_client(scheduler_address) as client:
        remote = run_study(spec, client=client)
        again = run_study(spec, client=client)
    for other in (remote, again):
        pd.testing.assert_frame_equal(local.samples, other.samples)
        pd.testing.assert_frame_equal(local.outputs, other.outputs)
        pd.testing.assert_frame_equal(local.measures, other.measures)
        assert local.sobol is not None and other.sobol is not None
        pd.testing.assert_frame_equal(local.sobol, other.sobol)


@pytest.mark.timeout(180)
def test_cli_scheduler_option_writes_the_local_results(scheduler_address: str, tmp_path: object,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    import json
    from pathlib import Path

    from sweep_helpers import write_synthetic

    from pcnl_rig.cli import main

    tmp = Path(str(tmp_path))
    spec = write_synthetic(tmp, samples=40, chunk=7)
    assert main(["sweep", str(spec), "--out", str(tmp / "local"), "--no-report", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["where"] == "local"
    assert main(["sweep", str(spec), "--out", str(tmp / "dask"), "--no-report", "--json",
                 "--scheduler", scheduler_address]) == 0
    assert json.loads(capsys.readouterr().out)["where"].startswith("Dask at tcp://127.0.0.1")
    local = pd.read_parquet(tmp / "local" / "samples.parquet")
    remote = pd.read_parquet(tmp / "dask" / "samples.parquet")
    pd.testing.assert_frame_equal(local, remote)
