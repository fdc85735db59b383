"""The notebook script of ``docs/api.md`` runs as written: the simulated rig in-process, a dry run, a short series,
one trial's ``/needle`` DataFrame and its comparison with the model — through ``pcnl_rig``'s public names only."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from docs_commands import ROOT

import pcnl_rig

API_DOC = ROOT / "docs" / "api.md"
MARKER = "<!-- api-example -->"


def example_script(text: str) -> str:
    """The Python block right after the marker."""
    found = re.search(re.escape(MARKER) + r"\s*```python\n(.*?)\n```", text, re.S)
    assert found is not None, f"{API_DOC}: no ```python block after {MARKER}"
    return found.group(1)


@pytest.mark.timeout(120)
def test_the_api_example_runs_as_written(tmp_path: Path) -> None:
    script = tmp_path / "api_example.py"
    script.write_text(example_script(API_DOC.read_text(encoding="utf-8")), encoding="utf-8")
    done = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=110,
                          check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout
    assert "2 trials" in out and "within the limits: True" in out
    assert "success →" in out, out
    assert re.search(r"peak: measured \d+\.\d\d N at \d+\.\d mm, model \d+\.\d\d N", out), out


def test_every_name_the_doc_tables_is_public() -> None:
    text = API_DOC.read_text(encoding="utf-8")
    table = text.split("## A notebook", 1)[0]
    for name in re.findall(r"^\| `(\w+)", table, re.M):
        assert name in pcnl_rig.__all__, name
    assert set(pcnl_rig.__all__) == {"__version__", *pcnl_rig._API}
    for name in pcnl_rig.__all__:
        assert getattr(pcnl_rig, name) is not None


def test_import_pcnl_rig_imports_nothing_heavy() -> None:
    done = subprocess.run([sys.executable, "-c", "import sys, pcnl_rig; "
                           "print(sorted(m for m in sys.modules if m.startswith('pcnl_rig.') or m in "
                           "('numpy', 'pandas', 'rich')))"], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]", done.stdout
