"""Shared helpers of the sweep tests: write a sweep TOML and build specs of the synthetic scenario."""

from __future__ import annotations

from pathlib import Path

from pcnl_rig.analysis.sensitivity.spec import StudySpec
from pcnl_rig.validation import validate

SYNTHETIC_TOML = """
name = "synthetic"
samples = {samples}
seed = {seed}
chunk_size = {chunk}
outputs = ["linear", "monotonic", "null"]

[scenario]
kind = "synthetic"

[[parameters]]
path = "synthetic.a"
distribution = "uniform"
low = 0.0
high = 1.0

[[parameters]]
path = "synthetic.b"
distribution = "normal"
mean = 0.5
std = 0.2

[[parameters]]
path = "synthetic.c"
distribution = "uniform"
low = -1.0
high = 1.0

[[findings]]
text = "c has almost no influence"
kind = "negligible"
parameter = "c"
outputs = ["linear", "null"]

[[findings]]
text = "a larger a raises the linear output"
kind = "linear"
parameter = "a"
outputs = ["linear"]
threshold = 0.8

[[findings]]
text = "b lowers the monotonic output"
kind = "sign"
parameter = "b"
outputs = ["monotonic"]
sign = -1
"""


def write_synthetic(tmp: Path, *, samples: int = 120, seed: int = 5, chunk: int = 32, extra: str = "") -> Path:
    path = tmp / "synthetic.toml"
    path.write_text(SYNTHETIC_TOML.format(samples=samples, seed=seed, chunk=chunk) + extra, encoding="utf-8")
    return path


def synthetic_spec(**changes: object) -> StudySpec:
    import tomllib

    data = tomllib.loads(SYNTHETIC_TOML.format(samples=120, seed=5, chunk=32))
    data.update(changes)
    return validate(StudySpec, data, "synthetic test spec")
