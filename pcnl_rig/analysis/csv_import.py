"""Import external measurements (CSV of time, displacement, force) into the same :class:`Run` that an MCAP gives.

The imported run has a ``/needle`` topic (index ``t_s``; columns depth_mm, velocity_mm_s, axial_force_n) and a
``run_start`` metadata record naming the source file and the column mapping, so every analysis works on both.

Lab exports come in many shapes; the reader takes what spreadsheets and DAQ software write:

- the separator is found from the header line (``,``, ``;`` or tab); with ``;`` or tab, a decimal comma (European
  locales: ``0,125``) is recognised from the data rows;
- a units row under the header (``s;mm;N``, ``[ms]``, ``(mN)``) is skipped, and its units are used when
  ``--units`` is not given (a ``--units`` that contradicts it is refused);
- without ``--csv-columns``, when the file has no ``time_s``/``displacement_mm``/``force_N`` columns, the header is
  read as people write it — ``Time (s)``, ``position [mm]``, ``Force_mN``, ``Fz`` — one column for each quantity,
  with the unit in the name used like a units row; a file without a header row is refused with the header to add;
- a time column that cannot be seconds — a sample interval above :data:`MAX_SAMPLE_INTERVAL_S`, as milliseconds
  read as seconds give — is refused with the unit that would fit in the message.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np
import pandas as pd

from pcnl_rig.analysis.trace import NEEDLE_TOPIC, velocity_from_depth
from pcnl_rig.errors import ConfigError, RigError
from pcnl_rig.recording import Run, load_run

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
    #: The units were given explicitly (``--units``); otherwise a units row in the file may set them.
    units_given: bool = False
    #: The columns were given explicitly (``--csv-columns``); otherwise the header may be recognised.
    columns_given: bool = False

    @classmethod
    def from_cli(cls, columns: str | None, units: str | None, force_sign: float = 1.0) -> CsvMapping:
        """Parse ``--csv-columns time,disp,force`` and ``--units s,mm,N``.

        :raises ConfigError: for a wrong number of entries or an unknown unit.
        """
        cols = _triple(columns, "--csv-columns", (cls.time_col, cls.displacement_col, cls.force_col))
        unit = _triple(units, "--units", (cls.time_unit, cls.displacement_unit, cls.force_unit))
        m = cls(*cols, *unit, force_sign=force_sign, units_given=units is not None, columns_given=columns is not None)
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


#: A measurement is sampled faster than this (s); a longer median interval means the time is not in seconds.
MAX_SAMPLE_INTERVAL_S = 0.5
_SEPARATORS = (",", ";", "\t")
_UNIT_ALIASES = {"sec": "s", "msec": "ms", "µs": "us", "μs": "us", "µm": "um", "μm": "um", "n": "N", "mn": "mN",
                 "kn": "kN"}


@dataclass(frozen=True)
class _Dialect:
    sep: str
    decimal: str
    units_row: list[str] | None  # the cells of a units row under the header, if there is one


def _head_lines(path: Path, n: int = 6) -> list[str]:
    import bz2
    import gzip
    import lzma

    openers: dict[str, Callable[..., IO[str]]] = {".gz": gzip.open, ".bz2": bz2.open, ".xz": lzma.open}
    opener = openers.get(path.suffix.lower(), open)
    with opener(path, "rt", encoding="utf-8-sig", errors="replace") as fh:
        return [line.rstrip("\r\n") for _, line in zip(range(n), fh, strict=False)]


def _is_number(cell: str, decimal: str) -> bool:
    text = cell.strip().strip('"')
    if decimal == ",":
        text = text.replace(".", "").replace(",", ".") if "," in text else text
    try:
        float(text)
    except ValueError:
        return False
    return True


def _dialect(path: Path) -> _Dialect:
    lines = [ln for ln in _head_lines(path) if ln.strip()]
    if not lines:
        raise RigError(f"{path}: the file is empty")
    header = lines[0]
    sep = max(_SEPARATORS, key=header.count)
    if header.count(sep) == 0:
        sep = ","
    rows = [ln.split(sep) for ln in lines[1:]]
    decimal = "."
    if sep != "," and any("," in c for r in rows for c in r):
        decimal = ","
    units_row = None
    if rows and rows[0] and not any(_is_number(c, decimal) for c in rows[0] if c.strip()):
        units_row = [c.strip().strip('"') for c in rows[0]]
    return _Dialect(sep, decimal, units_row)


def _unit(cell: str) -> str:
    text = cell.strip().strip("[]()").strip()
    return _UNIT_ALIASES.get(text, _UNIT_ALIASES.get(text.lower(), text))


#: Words a header uses for each quantity (lower case, without the unit).
_ROLE_WORDS = {
    "time": {"time", "t", "timestamp", "elapsed", "elapsed time", "zeit", "tijd", "temps"},
    "displacement": {"displacement", "disp", "position", "pos", "depth", "insertion depth", "stroke", "extension",
                     "x", "z", "distance", "verplaatsing", "weg"},
    "force": {"force", "f", "fx", "fz", "load", "axial force", "kraft", "kracht", "force x", "force z"},
}
_ROLE_UNITS = {"time": TIME_UNITS, "displacement": LENGTH_UNITS, "force": FORCE_UNITS}


def _name_and_unit(cell: str) -> tuple[str, str | None]:
    """``"Time (s)"`` → ("time", "s"); ``"force_mN"`` → ("force", "mN"); ``"Depth"`` → ("depth", None)."""
    text = cell.strip().strip('"')
    match = re.fullmatch(r"(.*?)[\s_]*[\[(]\s*([^\])]*?)\s*[\])]", text)
    if match:
        return match.group(1).strip().lower(), _unit(match.group(2))
    name, _, tail = text.rpartition("_")
    if name and any(_unit(tail) in table for table in _ROLE_UNITS.values()):
        return name.strip().lower(), _unit(tail)
    return text.lower(), None


def _recognise(path: Path, header: list[str], m: CsvMapping) -> tuple[CsvMapping, dict[str, str]]:
    """Find one time, displacement and force column in a header, and the units their names give.

    :raises ConfigError: when a quantity has no column or more than one, naming the columns and the fix.
    """
    chosen: dict[str, str] = {}
    units: dict[str, str] = {}
    for role, words in _ROLE_WORDS.items():
        hits = []
        for cell in header:
            name, unit = _name_and_unit(cell)
            if name.replace("_", " ") in words and (unit is None or unit in _ROLE_UNITS[role]):
                hits.append((cell, unit))
        if len(hits) != 1:
            found = "none" if not hits else "several: " + ", ".join(c for c, _ in hits)
            raise ConfigError(f"{path}: no column {m.time_col!r}, {m.displacement_col!r}, {m.force_col!r} and "
                              f"no single {role} column in the header ({found}); columns in the file: "
                              f"{', '.join(header) or 'none'} (choose them with --csv-columns time,displacement,force)")
        cell, unit = hits[0]
        chosen[role] = cell
        if unit is not None:
            units[cell] = unit
    from dataclasses import replace

    return replace(m, time_col=chosen["time"], displacement_col=chosen["displacement"],
                   force_col=chosen["force"]), units


def _read(path: Path, m: CsvMapping) -> tuple[pd.DataFrame, dict[str, str], CsvMapping]:
    """The three columns, the units a units row or the header's names give for them, and the mapping used."""
    try:
        dialect = _dialect(path)
        header = [str(c) for c in pd.read_csv(path, nrows=0, sep=dialect.sep).columns]
        first_row = _head_lines(path, 1)[0].split(dialect.sep)  # as written: pandas renames repeated cells
        if header and all(_is_number(c, dialect.decimal) for c in first_row if c.strip()):
            raise ConfigError(f"{path}: the first row holds numbers, not column names: the file has no header row "
                              f"(add one, e.g. {m.time_col},{m.displacement_col},{m.force_col})")
        usecols = [m.time_col, m.displacement_col, m.force_col]
        header_units: dict[str, str] = {}
        missing = [c for c in usecols if c not in header]
        if missing and not m.columns_given:
            m, header_units = _recognise(path, header, m)
            usecols = [m.time_col, m.displacement_col, m.force_col]
        elif missing:
            raise ConfigError(f"{path}: no column {', '.join(map(repr, missing))}; columns in the file: "
                              f"{', '.join(header) or 'none'} (choose them with --csv-columns time,displacement,force)")
        frame = pd.read_csv(path, usecols=list(usecols), sep=dialect.sep, decimal=dialect.decimal,
                            skiprows=[1] if dialect.units_row is not None else None)
        units = dict(header_units)
        if dialect.units_row is not None:
            for c in usecols:
                i = header.index(c)
                if i < len(dialect.units_row) and dialect.units_row[i]:
                    row_unit = _unit(dialect.units_row[i])
                    if units.get(c, row_unit) != row_unit:
                        raise ConfigError(f"{path}: column {c!r} names the unit {units[c]!r} but the units row "
                                          f"says {row_unit!r}")
                    units[c] = row_unit
        return frame, units, m
    except (ConfigError, RigError):
        raise  # already worded for the user (and a ValueError, which the next clause would re-wrap)
    except FileNotFoundError as err:
        raise RigError(f"{path}: file not found") from err
    except (OSError, ValueError, pd.errors.ParserError, UnicodeDecodeError, EOFError) as err:
        raise RigError(f"{path}: cannot read as CSV ({err})") from err


def _with_file_units(m: CsvMapping, units: dict[str, str], path: Path) -> CsvMapping:
    """The mapping with the units row's units where ``--units`` was not given.

    :raises ConfigError: when ``--units`` contradicts the units row, or the row names a unit we do not know.
    """
    fields = (("time_unit", m.time_col, TIME_UNITS), ("displacement_unit", m.displacement_col, LENGTH_UNITS),
              ("force_unit", m.force_col, FORCE_UNITS))
    update: dict[str, str] = {}
    for attr, col, table in fields:
        u = units.get(col)
        if u is None:
            continue
        if u not in table:
            raise ConfigError(f"{path}: the units row gives {u!r} for column {col!r} (known: {', '.join(table)}; "
                              "override with --units)")
        if m.units_given and getattr(m, attr) != u:
            raise ConfigError(f"{path}: --units says {getattr(m, attr)!r} for column {col!r} but the file's units "
                              f"row says {u!r}")
        update[attr] = u
    from dataclasses import replace

    return replace(m, **update)  # type: ignore[arg-type]


def _check_time(path: Path, m: CsvMapping, t_raw: np.ndarray) -> None:
    """:raises ConfigError: when the time column, read in its unit, cannot be seconds of a measurement."""
    dt_raw = np.diff(np.sort(t_raw))
    dt_raw = dt_raw[dt_raw > 0]
    if dt_raw.size == 0:
        raise ConfigError(f"{path}: column {m.time_col!r} does not increase (all {t_raw.size} values equal)")
    step = float(np.median(dt_raw)) * TIME_UNITS[m.time_unit]
    if step <= MAX_SAMPLE_INTERVAL_S:
        return
    fits = [u for u, k in TIME_UNITS.items() if 1e-5 <= float(np.median(dt_raw)) * k <= 0.05]
    hint = f"if it holds {fits[0]}, give --units {fits[0]},{m.displacement_unit},{m.force_unit}" if fits else \
        "give its unit with --units"
    raise ConfigError(f"{path}: column {m.time_col!r} read as {m.time_unit} gives one sample every {step:g} s "
                      f"(allowed: at most {MAX_SAMPLE_INTERVAL_S:g} s); it cannot be {m.time_unit}: {hint}")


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
    raw, file_units, m = _read(p, m)
    m = _with_file_units(m, file_units, p)
    try:
        t_raw = raw[m.time_col].to_numpy(dtype=float)
        t = t_raw * TIME_UNITS[m.time_unit]
        d = raw[m.displacement_col].to_numpy(dtype=float) * LENGTH_UNITS[m.displacement_unit] - contact_offset_mm
        f = raw[m.force_col].to_numpy(dtype=float) * FORCE_UNITS[m.force_unit] * m.force_sign
    except ValueError as err:
        raise RigError(f"{p}: a column holds non-numeric values ({err})") from err
    _check_time(p, m, t_raw[np.isfinite(t_raw)])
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
    return load_run(p)
