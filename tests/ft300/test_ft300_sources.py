"""The simulated sensor's wrench sources and error model (pure, no I/O beyond reading a CSV)."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from pcnl_rig.errors import ConfigError
from pcnl_rig.records import Wrench
from pcnl_rig.sim_doubles.ft300 import ConstantWrench, CsvTrace, SensorErrorModel, SensorErrors, WrenchSource

LIVER = Path("/work/shared/data/liver-insertions/liver1_insertion00.csv.gz")


def test_sources_satisfy_the_protocol() -> None:
    assert isinstance(ConstantWrench(Wrench(fz=-1.0)), WrenchSource)
    assert ConstantWrench(Wrench(fz=-1.0)).wrench_at(123) == Wrench(fz=-1.0)


def test_csv_trace_interpolates_with_insertion_as_negative_fz(tmp_path: Path) -> None:
    path = tmp_path / "trace.csv.gz"
    with gzip.open(path, "wt") as f:
        f.write("time_s,displacement_mm,force_N\n0.0,0,0.0\n1.0,5,2.0\n2.0,10,-1.0\n")
    trace = CsvTrace(path, start_mono_ns=1_000_000_000)
    assert trace.wrench_at(1_000_000_000) == Wrench()
    assert trace.wrench_at(1_500_000_000).fz == pytest.approx(-1.0)
    assert trace.wrench_at(2_000_000_000).fz == pytest.approx(-2.0)
    assert trace.wrench_at(2_500_000_000).fz == pytest.approx(-0.5)
    assert trace.wrench_at(9_000_000_000).fz == pytest.approx(1.0)  # holds the last value
    looped = CsvTrace(path, start_mono_ns=0, loop=True, axis="fx", sign=1.0)
    assert looped.wrench_at(2_500_000_000).fx == pytest.approx(1.0)  # 2.5 s ≡ 0.5 s
    assert looped.wrench_at(2_500_000_000).fz == 0.0


@pytest.mark.skipif(not LIVER.exists(), reason="shared liver data set not present")
def test_csv_trace_replays_a_liver_insertion() -> None:
    trace = CsvTrace(LIVER, start_mono_ns=0)
    assert 90 < trace.duration_s < 110
    fz = np.array([trace.wrench_at(int(t * 1e9)).fz for t in np.arange(0, 40, 0.01)])
    # The README: peak insertion force 1.1–3.4 N, positive in the file, so negative fz here.
    assert -3.5 < fz.min() < -1.0


def test_csv_trace_errors_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("t,f\n0,1\n")
    with pytest.raises(ConfigError, match=r"bad\.csv"):
        CsvTrace(path)


def test_error_model_is_seeded_and_has_bias_noise_and_drift() -> None:
    a = SensorErrorModel(SensorErrors(), seed=3, t0_ns=0)
    b = SensorErrorModel(SensorErrors(), seed=3, t0_ns=0)
    c = SensorErrorModel(SensorErrors(), seed=4, t0_ns=0)
    ts = [int(k * 1e7) for k in range(2000)]
    ra = np.array([a.apply(Wrench(), t).as_tuple() for t in ts])
    rb = np.array([b.apply(Wrench(), t).as_tuple() for t in ts])
    rc = np.array([c.apply(Wrench(), t).as_tuple() for t in ts])
    assert np.array_equal(ra, rb) and not np.array_equal(ra, rc)
    assert ra.mean(axis=0)[2] == pytest.approx(SensorErrors().bias.fz, abs=0.2)  # tens of newtons of bias
    assert ra.std(axis=0)[0] == pytest.approx(1.2, rel=0.1) and ra.std(axis=0)[2] == pytest.approx(0.5, rel=0.1)
    drift = a.offset_at(int(1800e9)) - a.offset_at(0)
    assert 0 < np.abs(drift[2]) < 15  # drifts, slowly: within the reported 3–10 N range of magnitude
    quiet = SensorErrorModel(SensorErrors(bias=Wrench()), seed=3, noise=False, t0_ns=0)
    assert quiet.apply(Wrench(fz=-4.0), 0) == Wrench(fz=-4.0)
