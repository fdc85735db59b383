"""The files the package ships: the insertion protocols, the example rig file and the sensitivity specs.

They live in this package (``protocols/``, ``rigs/``, ``sweeps/``), so an installed wheel has them wherever it is
installed; a checkout's top-level ``protocols/``, ``rigs/`` and ``sweeps/*.toml`` are symlinks to them, so the paths
the docs show work in both.  :func:`resolve_shipped` is the one lookup every loader of those kinds goes through.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path
from typing import Literal

from pcnl_rig.errors import ConfigError

ShippedKind = Literal["protocol", "rig", "sweep"]

#: Each kind's folder, in this package and at the top of a checkout.
FOLDERS: dict[ShippedKind, str] = {"protocol": "protocols", "rig": "rigs", "sweep": "sweeps"}


def shipped_dir(kind: ShippedKind) -> Path:
    """The installed folder of one kind of shipped file.

    :raises ConfigError: the package is not installed as files (a zip import), so its files have no path.
    """
    root = files(__name__) / FOLDERS[kind]
    if not isinstance(root, Path):
        raise ConfigError(f"pcnl-rig is installed in an archive ({root}): install it as files (pip install) to use "
                          f"its shipped {FOLDERS[kind]}")
    return root


def shipped(kind: ShippedKind) -> list[Path]:
    """The shipped files of one kind, sorted by name."""
    return sorted(shipped_dir(kind).glob("*.toml"))


def resolve_shipped(path: str | Path, kind: ShippedKind) -> Path:
    """``path`` if it exists; otherwise the shipped file it names (``protocols/NAME.toml``, ``NAME.toml`` or ``NAME``
    for a protocol, likewise ``rigs/…`` and ``sweeps/…``), so the docs' paths work from any folder.

    :param path: what the user gave.
    :param kind: which shipped folder a bare name refers to.
    :raises ConfigError: it neither exists nor names a shipped file (one line listing what ships).
    """
    given = Path(path)
    if given.exists() or given.is_symlink():  # a dangling link is the user's file: read_toml says what is wrong
        return given
    folder = FOLDERS[kind]
    parts = given.parts
    if not given.is_absolute() and (len(parts) == 1 or (len(parts) == 2 and parts[0] == folder)):
        name = parts[-1] if given.suffix == ".toml" else f"{parts[-1]}.toml"
        candidate = shipped_dir(kind) / name
        if candidate.is_file():
            return candidate
    names = ", ".join(p.stem for p in shipped(kind)) or "none"
    raise ConfigError(f"{given}: file not found, and not a shipped {kind} (shipped {folder}: {names}; give a path or "
                      f"one of those names)")
