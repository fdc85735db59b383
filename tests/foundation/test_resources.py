"""The shipped files (protocols, the example rig, the sweep specs) live in the package and are found by name from any
folder; a checkout's top-level folders are links to the packaged copies, never second copies."""

from __future__ import annotations

from pathlib import Path

import pytest

from pcnl_rig.analysis.sensitivity import load_spec
from pcnl_rig.config import load_rig
from pcnl_rig.errors import ConfigError
from pcnl_rig.experiment.protocol import load_protocol, placeholder_warnings, protocol_text
from pcnl_rig.resources import FOLDERS, resolve_shipped, shipped, shipped_dir

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("kind", list(FOLDERS))
def test_the_checkouts_folders_are_the_packaged_files(kind: str) -> None:
    top = sorted((ROOT / FOLDERS[kind]).glob("*.toml"))  # type: ignore[index]
    packaged = shipped(kind)  # type: ignore[arg-type]
    assert packaged and [p.name for p in top] == [p.name for p in packaged]
    for link, real in zip(top, packaged, strict=True):
        # One copy: each top-level file is a link into the package (a second copy would drift).
        assert link.is_symlink() or link.parent.is_symlink(), link
        assert link.resolve() == real.resolve()


@pytest.mark.parametrize("given", ["protocols/thesis-depth-series.toml", "thesis-depth-series.toml",
                                   "thesis-depth-series"])
def test_a_shipped_name_resolves_from_an_empty_folder(given: str, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert resolve_shipped(given, "protocol") == shipped_dir("protocol") / "thesis-depth-series.toml"


def test_an_existing_path_is_used_as_given(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    own = Path("protocols") / "thesis-depth-series.toml"
    own.parent.mkdir()
    own.write_text("# the lab's own edit\n", encoding="utf-8")
    assert resolve_shipped(own, "protocol") == own


@pytest.mark.parametrize("given", ["protocols/nope.toml", "nope", "rigs/thesis-depth-series.toml",
                                   "/abs/protocols/thesis-depth-series.toml", "a/b/thesis-depth-series.toml"])
def test_anything_else_is_one_line_listing_what_ships(given: str, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError) as err:
        resolve_shipped(given, "protocol")
    message = str(err.value)
    assert "\n" not in message and message.startswith(given)
    assert "thesis-depth-series, thesis-velocity-series" in message


def test_every_loader_finds_the_shipped_files_from_an_empty_folder(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert load_protocol("protocols/thesis-depth-series.toml").name == "thesis-depth-series"
    assert protocol_text("thesis-velocity-series") == (ROOT / "protocols" / "thesis-velocity-series.toml").read_bytes()
    assert placeholder_warnings("protocols/thesis-depth-series.toml")  # the shipped batch says EDIT-ME
    assert load_rig("rigs/example.toml") == load_rig(ROOT / "rigs" / "example.toml")
    assert load_spec("sweeps/tissue.toml").name == load_spec(ROOT / "sweeps" / "tissue.toml").name
    with pytest.raises(ConfigError, match="shipped sweeps: deflection, grid, tissue"):
        load_spec("sweeps/nope.toml")
