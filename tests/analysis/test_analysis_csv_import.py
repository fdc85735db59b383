"""CSV import into the same Run object as an MCAP, with column mapping and units."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from analysis_helpers import LIVER

from pcnl_rig.analysis.csv_import import CsvMapping, import_csv, load_any
from pcnl_rig.analysis.trace import trace_from_run
from pcnl_rig.errors import ConfigError, RigError
from pcnl_rig.recording import Run


def _write(path: Path, t: np.ndarray, d: np.ndarray, f: np.ndarray, names: tuple[str, str, str]) -> Path:
    pd.DataFrame({names[0]: t, names[1]: d, names[2]: f}).to_csv(path, index=False)
    return path


def test_columns_units_and_sign_are_applied(tmp_path: Path) -> None:
    t_ms = np.arange(0, 2000, 2.0) + 500.0  # ms, not starting at 0
    d_m = np.linspace(0, 0.01, t_ms.size)  # m
    f_mn = -np.linspace(0, 800, t_ms.size)  # mN, negative while inserting
    path = _write(tmp_path / "x.csv", t_ms, d_m, f_mn, ("Time", "Pos", "Fx"))
    mapping = CsvMapping.from_cli("Time,Pos,Fx", "ms,m,mN", force_sign=-1.0)
    run = import_csv(path, mapping)
    assert isinstance(run, Run)
    needle = run.topics["/needle"]
    assert needle.index.name == "t_s"
    assert needle.index[0] == 0.0 and needle.index[-1] == pytest.approx(1.998)
    assert needle["depth_mm"].iloc[-1] == pytest.approx(10.0)
    assert needle["axial_force_n"].iloc[-1] == pytest.approx(0.8)
    assert needle["velocity_mm_s"].iloc[len(needle) // 2] == pytest.approx(10.0 / 1.998, rel=1e-3)
    assert run.metadata["run_start"]["source_file"] == str(path)
    assert run.status == "success"


def test_missing_column_names_what_the_file_has(tmp_path: Path) -> None:
    path = _write(tmp_path / "y.csv", np.arange(20.0), np.arange(20.0), np.arange(20.0), ("a", "b", "c"))
    with pytest.raises(ConfigError, match=r"no single time column.*columns in the file: a, b, c.*--csv-columns"):
        import_csv(path)
    # Columns named on the command line are used as given, never guessed.
    with pytest.raises(ConfigError, match=r"no column 'time'.*columns in the file: a, b, c"):
        import_csv(path, CsvMapping.from_cli("time,b,c", None))


@pytest.mark.parametrize(("names", "t_scale", "d_scale", "f_scale"), [
    (("Time (s)", "Position (mm)", "Force (N)"), 1.0, 1.0, 1.0),
    (("time [ms]", "Depth [m]", "Force [mN]"), 1e3, 1e-3, 1e3),
    (("t", "x", "F"), 1.0, 1.0, 1.0),
    (("time_s", "position_mm", "force_mN"), 1.0, 1.0, 1e3),  # one of the usual names differs: all are read
])
def test_a_header_as_people_write_it_is_recognised_with_its_units(
        tmp_path: Path, names: tuple[str, str, str], t_scale: float, d_scale: float, f_scale: float) -> None:
    t = np.arange(0.0, 2.0, 0.001)
    d = 5.0 * t  # mm
    f = 0.1 * d  # N
    path = _write(tmp_path / "lab.csv", t * t_scale, d * d_scale, f * f_scale, names)
    needle = import_csv(path).topics["/needle"]
    assert needle.index[-1] == pytest.approx(t[-1])
    assert needle["depth_mm"].iloc[-1] == pytest.approx(d[-1])
    assert needle["axial_force_n"].iloc[-1] == pytest.approx(f[-1])


def test_two_candidate_columns_and_a_missing_header_are_refused_with_the_fix(tmp_path: Path) -> None:
    t = np.arange(0.0, 1.0, 0.01)
    both = tmp_path / "two_forces.csv"
    pd.DataFrame({"time (s)": t, "z (mm)": t, "Fx (N)": t, "Fz (N)": t}).to_csv(both, index=False)
    with pytest.raises(ConfigError, match=r"no single force column in the header \(several: Fx \(N\), Fz \(N\)\)"):
        import_csv(both)
    bare = tmp_path / "no_header.csv"
    pd.DataFrame({"a": t, "b": t, "c": t}).to_csv(bare, index=False, header=False)
    with pytest.raises(ConfigError, match=r"no header row \(add one, e.g. time_s,displacement_mm,force_N\)"):
        import_csv(bare)
    # A unit in a column's name that its units row contradicts is refused, not silently picked.
    clash = tmp_path / "clash.csv"
    clash.write_text("Time (s),Position (mm),Force (N)\nms,mm,N\n" + "".join(f"{i},{i},{i}\n" for i in range(20)))
    with pytest.raises(ConfigError, match=r"names the unit 's' but the units row says 'ms'"):
        import_csv(clash)


def test_bad_options_and_files_are_reported(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unit 'furlong'"):
        CsvMapping.from_cli(None, "s,furlong,N")
    with pytest.raises(ConfigError, match="three comma-separated"):
        CsvMapping.from_cli("a,b", None)
    with pytest.raises(RigError, match="not found"):
        import_csv(tmp_path / "nope.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,displacement_mm,force_N\n" + "1,2,x\n" * 20)
    with pytest.raises(RigError, match="non-numeric"):
        import_csv(bad)


def test_gzip_and_suffix_dispatch(tmp_path: Path) -> None:
    t = np.arange(0, 1, 0.01)
    raw = pd.DataFrame({"time_s": t, "displacement_mm": 5 * t, "force_N": t}).to_csv(index=False).encode()
    path = tmp_path / "z.csv.gz"
    path.write_bytes(gzip.compress(raw))
    run = load_any(path)
    assert len(run.topics["/needle"]) == t.size


def test_liver_file_imports_as_described_in_its_readme() -> None:
    run = import_csv(LIVER / "liver1_insertion00.csv.gz")
    tr = trace_from_run(run)
    assert tr.sample_rate_hz == pytest.approx(1000.0, rel=1e-3)
    assert 84.0 < tr.depth_mm.max() < 86.0
    assert 1.1 <= tr.force_n.max() <= 3.4 + 0.05
    assert -1.9 <= tr.force_n.min() <= -0.9
    assert np.median(tr.velocity_mm_s[tr.velocity_mm_s > 1.0]) == pytest.approx(5.0, rel=0.02)


def _lab_rows(n: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(n) * 0.01  # 100 Hz
    d = 5.0 * t  # 5 mm/s
    f = 0.02 * d + 0.125
    return t, d, f


def _european(x: float) -> str:
    return f"{x:.4f}".replace(".", ",")


def test_semicolon_with_decimal_comma(tmp_path: Path) -> None:
    t, d, f = _lab_rows()
    lines = ["time_s;displacement_mm;force_N"] + [";".join(map(_european, r)) for r in zip(t, d, f, strict=True)]
    p = tmp_path / "excel_de.csv"
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tr = trace_from_run(import_csv(p, CsvMapping()))
    assert tr.depth_mm[-1] == pytest.approx(d[-1], abs=1e-4)
    assert tr.force_n[0] == pytest.approx(0.125, abs=1e-4)
    assert np.median(tr.velocity_mm_s) == pytest.approx(5.0, rel=1e-3)


def test_tab_separated_with_a_units_row(tmp_path: Path) -> None:
    t, d, f = _lab_rows()
    lines = ["Time\tPos\tFx", "[ms]\t[m]\t[mN]"] + \
        ["\t".join(f"{v:.6g}" for v in r) for r in zip(t * 1e3, d / 1e3, f * 1e3, strict=True)]
    p = tmp_path / "daq.txt"
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    # The units come from the units row: no --units needed.
    tr = trace_from_run(import_csv(p, CsvMapping.from_cli("Time,Pos,Fx", None)))
    assert tr.t_s[-1] == pytest.approx(t[-1] - t[0])
    assert tr.depth_mm[-1] == pytest.approx(d[-1], rel=1e-5)
    assert tr.force_n[-1] == pytest.approx(f[-1], rel=1e-5)
    # --units that contradict the file's units row are refused, naming both.
    with pytest.raises(ConfigError, match="units row says 'ms'"):
        import_csv(p, CsvMapping.from_cli("Time,Pos,Fx", "s,m,mN"))


def test_semicolon_decimal_comma_and_units_row_together(tmp_path: Path) -> None:
    t, d, f = _lab_rows()
    lines = ["time_s;displacement_mm;force_N", "s;mm;N"] + \
        [";".join(map(_european, r)) for r in zip(t, d, f, strict=True)]
    p = tmp_path / "both.csv"
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tr = trace_from_run(import_csv(p))
    assert len(tr) == t.size and tr.force_n[-1] == pytest.approx(f[-1], abs=1e-4)


def test_milliseconds_under_a_seconds_header_are_refused_with_the_fix(tmp_path: Path) -> None:
    t, d, f = _lab_rows()
    p = _write(tmp_path / "ms.csv", t * 1e3, d, f, ("time_s", "displacement_mm", "force_N"))
    with pytest.raises(ConfigError) as err:
        import_csv(p, CsvMapping())
    msg = str(err.value)
    assert "ms.csv" in msg and "'time_s'" in msg and "every 10 s" in msg
    assert "--units ms,mm,N" in msg
    # Following the message works.
    tr = trace_from_run(import_csv(p, CsvMapping.from_cli(None, "ms,mm,N")))
    assert np.median(tr.velocity_mm_s) == pytest.approx(5.0, rel=1e-3)
