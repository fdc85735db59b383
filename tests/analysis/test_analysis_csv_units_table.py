"""CSV import: every unit a user may give is converted by its physical factor (not by its neighbour's, nor inverted),
and the time column's plausibility limit holds at its documented edge ("at most 0.5 s per sample")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pcnl_rig.analysis.csv_import import MAX_SAMPLE_INTERVAL_S, CsvMapping, import_csv
from pcnl_rig.analysis.trace import trace_from_run
from pcnl_rig.errors import ConfigError

#: The value in each unit of one and the same quantity: 1 s, 12.7 mm, 2.5 N written in that unit (by hand, from
#: the units' definitions, not from the importer's table).
TIMES = {"s": 1.0, "ms": 1e3, "us": 1e6, "ns": 1e9, "min": 1.0 / 60.0}
LENGTHS = {"mm": 12.7, "m": 0.0127, "cm": 1.27, "um": 12700.0, "in": 0.5}
FORCES = {"N": 2.5, "mN": 2500.0, "kN": 0.0025, "lbf": 2.5 / 4.4482216152605, "gf": 2.5 / 0.00980665}


def _ramp_csv(path: Path, time_per_s: float, length_per_12_7: float, force_per_2_5: float, step_s: float = 0.01,
              n: int = 101) -> Path:
    """A ramp from 0 to 12.7 mm and 0 to 2.5 N over (n − 1)·step_s seconds, written in the given units."""
    k = np.linspace(0.0, 1.0, n)
    t = np.arange(n) * step_s * time_per_s
    pd.DataFrame({"t": t, "d": k * length_per_12_7, "f": k * force_per_2_5}).to_csv(path, index=False)
    return path


@pytest.mark.parametrize("unit", sorted(LENGTHS))
def test_every_length_unit_converts_to_millimetres(tmp_path: Path, unit: str) -> None:
    p = _ramp_csv(tmp_path / "l.csv", 1.0, LENGTHS[unit], 2.5)
    tr = trace_from_run(import_csv(p, CsvMapping.from_cli("t,d,f", f"s,{unit},N")))
    assert tr.depth_mm[-1] - tr.depth_mm[0] == pytest.approx(12.7, rel=1e-9)


@pytest.mark.parametrize("unit", sorted(FORCES))
def test_every_force_unit_converts_to_newtons(tmp_path: Path, unit: str) -> None:
    p = _ramp_csv(tmp_path / "f.csv", 1.0, 12.7, FORCES[unit])
    tr = trace_from_run(import_csv(p, CsvMapping.from_cli("t,d,f", f"s,mm,{unit}")))
    assert tr.force_n[-1] == pytest.approx(2.5, rel=1e-9)


@pytest.mark.parametrize("unit", sorted(TIMES))
def test_every_time_unit_converts_to_seconds(tmp_path: Path, unit: str) -> None:
    p = _ramp_csv(tmp_path / "t.csv", TIMES[unit], 12.7, 2.5)
    tr = trace_from_run(import_csv(p, CsvMapping.from_cli("t,d,f", f"{unit},mm,N")))
    assert tr.t_s[-1] - tr.t_s[0] == pytest.approx(1.0, rel=1e-9)


def test_the_force_sign_option_flips_the_force(tmp_path: Path) -> None:
    p = _ramp_csv(tmp_path / "s.csv", 1.0, 12.7, -2.5)
    tr = trace_from_run(import_csv(p, CsvMapping.from_cli("t,d,f", "s,mm,N", force_sign=-1.0)))
    assert tr.force_n[-1] == pytest.approx(2.5, rel=1e-9)


def test_one_sample_every_half_second_is_the_last_interval_accepted(tmp_path: Path) -> None:
    assert MAX_SAMPLE_INTERVAL_S == 0.5  # the documented limit the two files below sit on and just past
    at = _ramp_csv(tmp_path / "at.csv", 1.0, 12.7, 2.5, step_s=0.5, n=40)
    tr = trace_from_run(import_csv(at, CsvMapping.from_cli("t,d,f", "s,mm,N")))
    assert tr.t_s[-1] - tr.t_s[0] == pytest.approx(19.5)
    past = _ramp_csv(tmp_path / "past.csv", 1.0, 12.7, 2.5, step_s=0.5 + 2.0**-10, n=40)
    with pytest.raises(ConfigError, match=r"past\.csv.*'t'.*at most 0\.5 s"):
        import_csv(past, CsvMapping.from_cli("t,d,f", "s,mm,N"))
