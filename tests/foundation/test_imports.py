"""No import circle in the package, hidden or not.

Every module imports first, on its own (a circle shows as an ImportError or an AttributeError on a half-initialised
module in some order); and no module hides a circle behind an import inside a function, except where a comment says
why the import is late.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pcnl_rig

PACKAGE = Path(pcnl_rig.__file__).parent

#: Files whose function-level imports of pcnl_rig are on purpose, and why.
LATE_IMPORTS_ALLOWED = {
    "commands": "the CLI loads each command's dependencies only when it runs (commands/__init__.py)",
    "cli.py": "the entry point; imports command modules by name",
    "recording/live.py": "the viewer SDKs (rerun, foxglove) load only when a live view is asked for",
    "experiment/session.py": "rerun loads only for --view",
    "sim_doubles/__init__.py": "lazy package exports: one double does not import the model and the other double",
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> list[str]:
    return sorted(_module_name(p) for p in PACKAGE.rglob("*.py"))


_IMPORT_EACH_FIRST = """
import importlib, sys, traceback
failed = []
for name in sys.argv[1:]:
    for loaded in [m for m in sys.modules if m == "pcnl_rig" or m.startswith("pcnl_rig.")]:
        del sys.modules[loaded]
    try:
        importlib.import_module(name)
    except Exception:
        failed.append(name + ": " + traceback.format_exc(limit=-3))
print("\\n".join(failed))
sys.exit(1 if failed else 0)
"""


def test_every_module_imports_first() -> None:
    # One interpreter, but the package is unloaded before each module: each is the first of pcnl_rig imported, so a
    # circle through it fails whatever order the rest of the suite imports things in.
    modules = _modules()
    assert len(modules) > 100
    done = subprocess.run([sys.executable, "-c", _IMPORT_EACH_FIRST, *modules], capture_output=True, text=True,
                          timeout=240, check=False)
    assert done.returncode == 0, done.stdout + done.stderr


def _late_imports(path: Path) -> list[str]:
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    return _scan(path.read_text(encoding="utf-8"), package, path.relative_to(PACKAGE).as_posix())


def _scan(source: str, package: str, label: str) -> list[str]:
    """``label:line module`` of every import of pcnl_rig inside a function (``package``: where ``.`` points)."""
    tree = ast.parse(source, label)
    found = []
    for fn in ast.walk(tree):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
                names = [".".join([*base, node.module] if node.module else base)]
            else:
                continue
            found += [f"{label}:{node.lineno} {n}" for n in names
                      if n == "pcnl_rig" or n.startswith("pcnl_rig.")]
    return sorted(set(found))


def _allowed(path: Path) -> bool:
    rel = path.relative_to(PACKAGE).as_posix()
    return any(rel == key or rel.startswith(key + "/") for key in LATE_IMPORTS_ALLOWED)


def test_no_function_level_import_of_the_package_outside_the_allow_list() -> None:
    late = [hit for p in sorted(PACKAGE.rglob("*.py")) if not _allowed(p) for hit in _late_imports(p)]
    assert late == [], ("function-level imports of pcnl_rig (a hidden circle? move the shared piece to a module both "
                        "can import; a heavy optional dependency: add the file to LATE_IMPORTS_ALLOWED with why): "
                        + "; ".join(late))


def test_the_scan_sees_late_imports() -> None:
    source = "def f():\n    from pcnl_rig.errors import RigError\n    from .records import Pose\n    import json\n"
    assert _scan(source, "pcnl_rig", "x.py") == ["x.py:2 pcnl_rig.errors", "x.py:3 pcnl_rig.records"]
