"""A site with no gel under it, on the simulated rig (default scene, noisy FT300 double, production drivers, the CLI):
the dry run names the site, the trial ends as ``no_contact``, the series goes on, and ``pcnl-rig run`` exits 4.

Exit codes of ``pcnl-rig run`` (``pcnl_rig/cli.py``): 0 every trial a success; 4 (EXIT_NO_CONTACT) no trial failed but
at least one met no gel; 2 a trial failed, a file or device was refused; 130 interrupted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from experiment_helpers import ROOT, fast_protocol_dict, write_protocol

from pcnl_rig.cli import EXIT_NO_CONTACT, main
from pcnl_rig.config import rig_to_toml
from pcnl_rig.experiment.index import read_index
from pcnl_rig.experiment.predict import model_params, predict_curve
from pcnl_rig.experiment.protocol import load_protocol
from pcnl_rig.recording.loader import load_run
from pcnl_rig.sim_doubles.simrig import SimRig
from pcnl_rig.sim_doubles.world import GelScene

pytestmark = pytest.mark.timeout(180)


def _protocol(tmp_path: Path) -> Path:
    data: dict[str, Any] = fast_protocol_dict()
    data["protocol"]["name"] = "no-gel-check"
    data["gel"]["batch"] = "test-batch"
    # First site: on the table beside the pipe, where the simulated scene has no gel; second: the pipe's V2.
    data["sites"] = [{"name": "BARE", "surface": [0.50, 0.0, 0.10]}, {"name": "V2", "surface": [0.40, -0.04, 0.10]}]
    data["zeroing"]["samples"] = 100  # as the shipped protocols: the noise estimate and the offset need them
    data["insertion"].update(speed_mm_s=20.0)
    # 40 mm into where gel should be: the model then expects ~3 × the noise band (at 20 mm only ~2.1 ×, just over
    # the check's CONFIDENCE of 2, and a busy machine's missed samples widen the band below it: no verdict).
    data["series"].update(speeds_mm_s=[20.0], depths_mm=[40.0, 15.0], on_trip="stop")
    return write_protocol(tmp_path, data)


def test_site_without_gel_is_no_contact_and_run_exits_4(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    protocol = _protocol(tmp_path)
    out = tmp_path / "runs"
    with SimRig(seed=5) as sim:  # the default scene, the FT300 double's datasheet noise
        rig = tmp_path / "sim.toml"
        rig.write_text(rig_to_toml(sim.rig), encoding="utf-8")
        assert main(["run", str(protocol), "--rig", str(rig), "--dry-run"]) == 0
        dry = " ".join(capsys.readouterr().out.split())
        assert "NO GEL trial 1 site BARE" in dry and "site V2" not in dry
        code = main(["run", str(protocol), "--rig", str(rig), "--operator", "T", "--out", str(out), "--model", "gel10"])
    err = " ".join(capsys.readouterr().err.split())
    assert code == EXIT_NO_CONTACT == 4, err
    (series_dir,) = out.glob("*_no-gel-check")
    rows = read_index(series_dir / "index.csv")
    assert [(r["site"], r["status"]) for r in rows] == [("BARE", "no_contact"), ("V2", "success")]
    assert "never left the noise band" in str(rows[0]["reason"])
    bare = load_run(series_dir / "trial_001_BARE_20mms_40mm_r1.mcap")
    assert bare.status == "no_contact" and "noise band" in str(bare.metadata["run_stop"]["reason"])
    assert load_run(series_dir / "series.mcap").status == "no_contact"
    # run --model records the model's curve on /model/prediction, as the demo does (one predictor for both).
    v2 = load_run(series_dir / "trial_002_V2_20mms_15mm_r1.mcap")
    assert v2.status == "success"
    expected = predict_curve(model_params("gel10"), 20.0, 15.0, accel_mm_s2=1500.0, standoff_mm=5.0)
    recorded = v2["/model/prediction"]
    assert len(recorded) > 50
    assert recorded["axial_force_n"].max() == pytest.approx(expected.peak_n, rel=0.05)
    assert recorded["depth_mm"].max() == pytest.approx(15.0, abs=0.5)
    assert "no_contact" in err


def test_default_scene_has_fresh_gel_under_every_site_of_every_shipped_protocol() -> None:
    # Read from protocols/ itself: a protocol added there must come with gel in the simulated scene.
    scene = GelScene.default()
    owner: dict[str, str] = {}
    for path in sorted((ROOT / "protocols").glob("*.toml")):
        protocol = load_protocol(path)
        deepest = max(protocol.series.depths_mm)
        for site in protocol.sites:
            volume = scene.volume_under(site.surface, deepest)
            assert volume is not None, f"{path.name}: site {site.name} has no gel under it"
            # One volume per site across all protocols: series run back to back never enter opened gel.
            assert volume.name not in owner, f"{path.name}: {site.name} shares {volume.name} with {owner[volume.name]}"
            owner[volume.name] = f"{path.name}:{site.name}"
    assert len(owner) >= 9


def test_gel_put_under_an_own_site_is_met_and_run_exits_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # What `pcnl-rig sim serve --gel-under PROTOCOL` does for a layout of one's own.
    protocol = _protocol(tmp_path)
    scene = GelScene.default().with_gel_under([s.surface for s in load_protocol(protocol).sites])
    assert len(scene.volumes) == len(GelScene.default().volumes) + 1  # V2 already had gel; BARE got its own
    out = tmp_path / "runs"
    with SimRig(scene, seed=5) as sim:
        rig = tmp_path / "sim.toml"
        rig.write_text(rig_to_toml(sim.rig), encoding="utf-8")
        assert main(["run", str(protocol), "--rig", str(rig), "--dry-run"]) == 0
        dry = " ".join(capsys.readouterr().out.split())
        assert "NO GEL" not in dry and "every site has gel under it" in dry  # the rig file carries its scene
        code = main(["run", str(protocol), "--rig", str(rig), "--operator", "T", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    (series_dir,) = out.glob("*_no-gel-check")
    assert [r["status"] for r in read_index(series_dir / "index.csv")] == ["success", "success"]
