"""Import external measurements (CSV of time, displacement, force) into the same :class:`Run` that an MCAP gives.

The imported run has a ``/needle`` topic (index ``t_s``; columns depth_mm, velocity_mm_s, axial_force_n) and a
``run_start`` metadata record naming the source file and the column mapping, so every analysis works on both.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from pcnl_rig.analysis.trace import NEEDLE_TOPIC, velocity_from_depth
from pcnl_rig.errors import ConfigError, RigError
from pcnl_rig.recording import Run

#: Unit → factor to the run's units (s, mm, N).
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9, "min": 60.0}
LENGTH_UNITS = {"mm": 1.0, "m": 1000.0, "cm": 10.0, "um": 1e-3, "in": 25.4}
FORCE_UNITS = {"N": 1.0, "mN": 1e-3, "kN": 1e3, "lbf": 4.4482216152605, "gf": 9.80665e-3}


@dataclass(frozen=True)
class CsvMapping:
    """Which CSV columns hold time, displacement and force, and in which units."""

    time_col: str = "time_s"
    displacement_col: str = "displacement_mm"
    force_col: str = "force_N"
    time_unit: str = "s"
    displacement_unit: str = "mm"
    force_unit: str = "N"
    #: +1 if the file's force is positive while inserting (resisting), -1 to flip it.
    force_sign: float = 1.0

    @classmethod
    def from_cli(cls, columns: str | None, units: str | None, force_sign: float = 1.0) -> CsvMapping:
        """Parse ``--csv-columns time,disp,force`` and ``--units s,mm,N``.

        :raises ConfigError: for a wrong number of entries or an unknown unit.
        """
        cols = _triple(columns, "--csv-columns", (cls.time_col, cls.displacement_col, cls.force_col))
        unit = _triple(units, "--units", (cls.time_unit, cls.displacement_unit, cls.force_unit))
        m = cls(*cols, *unit, force_sign=force_sign)
        m.check_units()
        return m

    def check_units(self) -> None:
        """:raises ConfigError: naming the unit and the allowed ones."""
        for value, table, what in ((self.time_unit, TIME_UNITS, "time"), (self.displacement_unit, LENGTH_UNITS,
                                   "displacement"), (self.force_unit, FORCE_UNITS, "force")):
            if value not in table:
                raise ConfigError(f"CSV {what} unit {value!r} is unknown (allowed: {', '.join(table)})")
        if self.force_sign not in (1.0, -1.0):
            raise ConfigError(f"CSV force sign {self.force_sign!r} must be +1 or -1")


def _triple(text: str | None, option: str, default: tuple[str, str, str]) -> tuple[str, str, str]:
    if text is None:
        return default
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 3 or not all(parts):
        raise ConfigError(f"{option} {text!r}: give three comma-separated names (time, displacement, force), "
                          f"e.g. {','.join(default)}")
    return parts[0], parts[1], parts[2]


def _read(path: Path, usecols: Sequence[str]) -> pd.DataFrame:
    try:
        header = [str(c) for c in pd.read_csv(path, nrows=0).columns]
        missing = [c for c in usecols if c not in header]
        if missing:
            raise ConfigError(f"{path}: no column {', '.join(map(repr, missing))}; columns in the file: "
                              f"{', '.join(header) or 'none'} (choose them with --csv-columns time,displacement,force)")
        return pd.read_csv(path, usecols=list(usecols))
    except ConfigError:
        raise  # already worded for the user (and a ValueError, which the next clause would re-wrap)
    except FileNotFoundError as err:
        raise RigError(f"{path}: file not found") from err
    except (OSError, ValueError, pd.errors.ParserError, UnicodeDecodeError, EOFError) as err:
        raise RigError(f"{path}: cannot read as CSV ({err})") from err


def import_csv(path: str | Path, mapping: CsvMapping | None = None, *, contact_offset_mm: float = 0.0) -> Run:
    """Read a CSV of time, displacement and force into a :class:`Run` with a ``/needle`` topic.

    Compressed files (``.gz``, ``.zip``, …) are read directly.  Time is shifted so the first sample is at 0 s.

    :param contact_offset_mm: subtracted from the displacement to give depth below the surface (0: keep as is; the
        analysis finds the contact itself).
    :raises ConfigError: for a missing column or unknown unit; :raises RigError: for an unreadable file or bad values.
    """
    m = mapping or CsvMapping()
    m.check_units()
    p = Path(path)
    raw = _read(p, (m.time_col, m.displacement_col, m.force_col))
    try:
        t = raw[m.time_col].to_numpy(dtype=float) * TIME_UNITS[m.time_unit]
        d = raw[m.displacement_col].to_numpy(dtype=float) * LENGTH_UNITS[m.displacement_unit] - contact_offset_mm
        f = raw[m.force_col].to_numpy(dtype=float) * FORCE_UNITS[m.force_unit] * m.force_sign
    except ValueError as err:
        raise RigError(f"{p}: a column holds non-numeric values ({err})") from err
    ok = np.isfinite(t) & np.isfinite(d) & np.isfinite(f)
    if ok.sum() < 10:
        raise RigError(f"{p}: only {int(ok.sum())} rows with finite time, displacement and force")
    t, d, f = t[ok], d[ok], f[ok]
    order = np.argsort(t, kind="stable")
    t, d, f = t[order] - t[order][0], d[order], f[order]
    needle = pd.DataFrame({"depth_mm": d, "velocity_mm_s": velocity_from_depth(t, d), "axial_force_n": f},
                          index=pd.Index(t, name="t_s"))
    start = {"source": "csv", "source_file": str(p), "columns": f"{m.time_col},{m.displacement_col},{m.force_col}",
             "units": f"{m.time_unit},{m.displacement_unit},{m.force_unit}", "force_sign": m.force_sign,
             "samples": int(t.size), "run_id": p.name}
    stop = {"status": "success", "reason": "imported"}
    return Run(topics={NEEDLE_TOPIC: needle}, metadata={"run_start": start, "run_stop": stop}, path=p)


def load_any(path: str | Path, mapping: CsvMapping | None = None) -> Run:
    """Load an MCAP run or import a CSV (by its suffix: ``.csv``, ``.csv.gz``, ``.txt``)."""
    p = Path(path)
    suffixes = [s.lower() for s in p.suffixes]
    if ".csv" in suffixes or ".txt" in suffixes:
        return import_csv(p, mapping)
    from pcnl_rig.recording import load_run

    return load_run(p)
