"""Insertion protocol files (TOML): the schema, and the complete validation done before anything moves.

A protocol describes one experiment series on one gel phantom: the gel and needle used, the entry sites (one per gel
volume, so every insertion enters fresh gel), how to approach, zero, insert, dwell and retract, the limits to enforce
and the series of trials (speeds × depths × repeats).  Units are mm, mm/s, mm/s², s, N; site positions are metres
in the robot base frame (what the teach pendant shows).

Validation happens in two layers, both before the arm moves:

* :func:`load_protocol` — the schema: types, unknown keys and per-field ranges (pydantic, via
  :func:`~pcnl_rig.validation.load_toml_model`);
* :func:`check_protocol` — everything that needs more than one field or the rig file: enough fresh sites for the
  series, limits no looser than the rig's, speeds reachable before the gel surface, sites inside the workspace…

Both raise :class:`~pcnl_rig.errors.ConfigError` listing *every* problem as ``file: field 'x' = value: problem
(allowed: …)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from pcnl_rig.config import Coord, RigConfig, Workspace
from pcnl_rig.errors import ConfigError
from pcnl_rig.paths import NAME_PATTERN
from pcnl_rig.resources import resolve_shipped
from pcnl_rig.validation import StrictModel as FrozenModel
from pcnl_rig.validation import join_problems, load_toml_model, placeholders, problem_line, read_toml, shown, validate

Speed = Annotated[float, Field(gt=0, le=1000)]
Depth = Annotated[float, Field(gt=0, le=300)]
#: A short label (gel batch, needle type …): one line, bounded (it is copied into every recording).
Label = Annotated[str, Field(min_length=1, max_length=200, pattern=r"^[^\x00-\x1f\x7f]*$")]
#: Free text (description, recipe): bounded, no control characters but newlines and tabs.
Text = Annotated[str, Field(max_length=2000, pattern=r"^[^\x00-\x08\x0b-\x1f\x7f]*$")]


class ProtocolInfo(FrozenModel):
    """What the protocol is."""

    name: str = Field(min_length=1, max_length=80, pattern=NAME_PATTERN)
    description: Text = ""


class MetadataSpec(FrozenModel):
    """Per-run metadata the operator must give (bluesky-style validators: a run without them does not start)."""

    require_operator: bool = True
    require_notes: bool = False


class GelSpec(FrozenModel):
    """The phantom: temperature and cure time change penetration markedly, so they are recorded with every run."""

    concentration_pct: float = Field(gt=0, le=50)
    bloom: int = Field(ge=50, le=400)
    temperature_c: float = Field(ge=-5, le=40)
    cure_time_h: float = Field(ge=0, le=720)
    batch: Label
    recipe: Text = ""


class NeedleSpec(FrozenModel):
    """The needle mounted for this series."""

    type: Label
    gauge: int = Field(ge=10, le=34)
    length_mm: float = Field(gt=0, le=500)


class Site(FrozenModel):
    """One entry site: a point on a gel surface (base frame, m).  The needle enters straight down (−z)."""

    #: Part of the trial's file name: letters, digits, ``.``, ``_`` and ``-`` only.
    name: str = Field(min_length=1, max_length=40, pattern=NAME_PATTERN)
    #: x, y, z of the gel surface at the entry point (m, base frame).
    surface: tuple[Coord, Coord, Coord]
    #: Which gel volume the site belongs to (defaults to the site's name): two sites of one volume are only fresh
    #: if they are far enough apart.
    volume: str = Field(default="", max_length=40, pattern=r"^[A-Za-z0-9._-]*$")


class ApproachSpec(FrozenModel):
    """Moving to a site: travel at a clearance height, descend to a stand-off above the surface, settle."""

    #: Travel height above the highest gel surface when moving between sites (mm).
    clearance_mm: float = Field(default=50.0, ge=5, le=500)
    #: Distance above the surface where the insertion starts; the needle must reach constant speed within it (mm).
    standoff_mm: float = Field(default=10.0, ge=1, le=200)
    speed_mm_s: float = Field(default=50.0, gt=0, le=1000)
    acceleration_mm_s2: float = Field(default=500.0, gt=0, le=10000)
    #: Wait after arriving at the stand-off, so the arm and the gel are still before zeroing (s).
    settle_s: float = Field(default=0.5, ge=0, le=60)


class ZeroingSpec(FrozenModel):
    """Software zeroing of the sensor at the stand-off, needle in air."""

    samples: int = Field(default=100, ge=1, le=10000)


class InsertionSpec(FrozenModel):
    """The constant-velocity insertion.  ``speed_mm_s`` / ``depth_mm`` are the defaults the series may override."""

    speed_mm_s: float = Field(default=20.0, gt=0, le=1000)
    depth_mm: float = Field(default=50.0, gt=0, le=300)
    acceleration_mm_s2: float = Field(default=1000.0, gt=0, le=10000)
    #: Hold at full depth before retracting (s).
    dwell_s: float = Field(default=1.0, ge=0, le=600)


class RetractionSpec(FrozenModel):
    """Pulling the needle back out to the clearance height."""

    speed_mm_s: float = Field(default=20.0, gt=0, le=1000)
    acceleration_mm_s2: float = Field(default=500.0, gt=0, le=10000)


AfterTripAction = Literal["retract", "hold"]


class AfterTripSpec(FrozenModel):
    """What the arm does after a safety trip, by the phase the trip happened in.

    ``"retract"`` pulls the needle out along its axis to the travel height, watched by every monitor the devices can
    still serve; ``"hold"`` leaves it where it stopped.  A trip that leaves the arm unseen or unable to move
    (protective or emergency stop, stopped control program, silent robot stream, a stop that failed) always holds.
    """

    travel: AfterTripAction = "hold"
    approach: AfterTripAction = "hold"
    settle: AfterTripAction = "hold"
    zero: AfterTripAction = "hold"
    insert: AfterTripAction = "retract"
    dwell: AfterTripAction = "retract"
    retract: AfterTripAction = "retract"

    def action(self, phase: str) -> AfterTripAction:
        """The rule for ``phase`` (a phase of the plan)."""
        value: AfterTripAction = getattr(self, phase, "hold")
        return value


class ProtocolLimits(FrozenModel):
    """Limits enforced on every sample of this series; each must be within the rig file's limits."""

    max_force_n: float = Field(default=40.0, gt=0, le=300)
    #: Deepest allowed tip position below the site's surface (mm).
    max_depth_mm: float = Field(default=155.0, gt=0, le=300)
    #: The TCP must stay in this box; ``None`` means the rig's workspace.
    workspace: Workspace | None = None


class SeriesSpec(FrozenModel):
    """The trials: every speed × every depth × ``repeats``, each assigned to its own fresh site in order."""

    speeds_mm_s: list[Speed] = Field(min_length=1, max_length=100)
    depths_mm: list[Depth] = Field(min_length=1, max_length=100)
    repeats: int = Field(default=1, ge=1, le=100)
    #: ``"stop"``: a failed trial (safety trip) ends the series; ``"continue"``: go on with the next trial on a fresh
    #: site.  A protective or emergency stop, or a lost device, always ends the series.
    on_trip: Literal["stop", "continue"] = "stop"
    #: Trial order: speed-major (``"speed_first"``) or depth-major (``"depth_first"``).
    order: Literal["speed_first", "depth_first"] = "speed_first"


class Protocol(FrozenModel):
    """A whole protocol file."""

    protocol: ProtocolInfo
    metadata: MetadataSpec = MetadataSpec()
    gel: GelSpec
    needle: NeedleSpec
    sites: list[Site] = Field(min_length=1, max_length=1000)
    approach: ApproachSpec = ApproachSpec()
    zeroing: ZeroingSpec = ZeroingSpec()
    insertion: InsertionSpec = InsertionSpec()
    retraction: RetractionSpec = RetractionSpec()
    limits: ProtocolLimits = ProtocolLimits()
    after_trip: AfterTripSpec = AfterTripSpec()
    series: SeriesSpec

    @property
    def name(self) -> str:
        return self.protocol.name

    @property
    def n_trials(self) -> int:
        s = self.series
        return len(s.speeds_mm_s) * len(s.depths_mm) * s.repeats


#: Two entry points in one gel volume closer than this are not fresh gel for each other (mm).
MIN_SITE_SPACING_MM = 15.0


class Problems:
    """Collects every cross-field problem of a file, then raises them together."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.lines: list[str] = []

    def add(self, field: str, value: object, problem: str, allowed: str) -> None:
        self.lines.append(problem_line(self.source, field, shown(value), problem, allowed))

    def raise_if_any(self, what: str = "problem(s)") -> None:
        if self.lines:
            raise ConfigError(join_problems(self.source, self.lines, what))


def load_protocol(path: str | Path) -> Protocol:
    """Load a protocol file (or a shipped one by name: :func:`~pcnl_rig.resources.resolve_shipped`) and validate its
    schema (types, unknown keys, per-field ranges).

    :raises ConfigError: naming the file, each bad field, its value and the allowed range.
    """
    return load_toml_model(Protocol, resolve_shipped(path, "protocol"))


def protocol_from_dict(data: dict[str, object], source: str = "<protocol>") -> Protocol:
    """Validate a protocol given as a mapping (tests, generated protocols)."""
    return validate(Protocol, dict(data), source)


def placeholder_warnings(path: str | Path) -> list[str]:
    """One line per template value nobody filled in (``batch = "EDIT-ME"``), to show before anything moves."""
    return [f"{path}: field '{field}' = {value!r} is a placeholder: write the real value before a real run"
            for field, value in placeholders(read_toml(resolve_shipped(path, "protocol")))]


def protocol_text(path: str | Path) -> bytes:
    """The protocol file's bytes, as recorded with every run (so a run can be repeated from its file)."""
    resolved = resolve_shipped(path, "protocol")
    read_toml(resolved)  # same errors as loading, for a file that vanished
    return resolved.read_bytes()


def effective_workspace(protocol: Protocol, rig: RigConfig) -> Workspace:
    """The box the TCP must stay in: the protocol's own, if it has one (checked to lie inside the rig's)."""
    return protocol.limits.workspace or rig.limits.workspace


def check_protocol(protocol: Protocol, rig: RigConfig, source: str = "<protocol>") -> None:
    """Every check that needs more than one field, or the rig file.  Nothing moves before this passes.

    :raises ConfigError: listing every problem, each naming the file, field, value and allowed range.
    """
    p = Problems(source)
    _check_limits_against_rig(protocol, rig, p)
    _check_speeds(protocol, rig, p)
    _check_sites(protocol, rig, p)
    p.raise_if_any()


def _check_limits_against_rig(protocol: Protocol, rig: RigConfig, p: Problems) -> None:
    lim, rl = protocol.limits, rig.limits
    if lim.max_force_n > rl.max_force_n:
        p.add("limits.max_force_n", lim.max_force_n, "looser than the rig file's limit", f"≤ {rl.max_force_n} N")
    if lim.max_depth_mm > rl.max_depth_mm:
        p.add("limits.max_depth_mm", lim.max_depth_mm, "looser than the rig file's limit", f"≤ {rl.max_depth_mm} mm")
    if lim.workspace is not None:
        for axis in ("x", "y", "z"):
            lo, hi = getattr(lim.workspace, axis)
            rlo, rhi = getattr(rl.workspace, axis)
            if lo < rlo or hi > rhi:
                p.add(f"limits.workspace.{axis}", [lo, hi], "reaches outside the rig file's workspace",
                      f"within [{rlo}, {rhi}] m")
    for i, depth in enumerate(protocol.series.depths_mm):
        if depth > lim.max_depth_mm:
            p.add(f"series.depths_mm[{i}]", depth, "deeper than the protocol's depth limit",
                  f"≤ limits.max_depth_mm = {lim.max_depth_mm} mm")
        if depth > rl.max_depth_mm:
            p.add(f"series.depths_mm[{i}]", depth, "deeper than the rig file's depth limit",
                  f"≤ {rl.max_depth_mm} mm")
    needle = protocol.needle.length_mm
    for i, depth in enumerate(protocol.series.depths_mm):
        # The sensor and holder sit behind the needle: inserting deeper than the needle is long drives them into gel.
        if depth >= needle - 10.0:
            p.add(f"series.depths_mm[{i}]", depth, "leaves less than 10 mm of the needle out of the gel",
                  f"< needle.length_mm − 10 = {needle - 10.0} mm")


def _check_speeds(protocol: Protocol, rig: RigConfig, p: Problems) -> None:
    rl = rig.limits
    named = [
        ("approach.speed_mm_s", protocol.approach.speed_mm_s, rl.max_speed_mm_s, "mm/s"),
        ("retraction.speed_mm_s", protocol.retraction.speed_mm_s, rl.max_speed_mm_s, "mm/s"),
        ("insertion.speed_mm_s", protocol.insertion.speed_mm_s, rl.max_speed_mm_s, "mm/s"),
        ("approach.acceleration_mm_s2", protocol.approach.acceleration_mm_s2, rl.max_acceleration_mm_s2, "mm/s²"),
        ("insertion.acceleration_mm_s2", protocol.insertion.acceleration_mm_s2, rl.max_acceleration_mm_s2, "mm/s²"),
        ("retraction.acceleration_mm_s2", protocol.retraction.acceleration_mm_s2, rl.max_acceleration_mm_s2,
         "mm/s²"),
    ]
    named += [(f"series.speeds_mm_s[{i}]", v, rl.max_speed_mm_s, "mm/s")
              for i, v in enumerate(protocol.series.speeds_mm_s)]
    for field, value, limit, unit in named:
        if value > limit:
            p.add(field, value, "faster than the rig file allows", f"≤ {limit} {unit}")
    accel = protocol.insertion.acceleration_mm_s2
    standoff = protocol.approach.standoff_mm
    for i, v in enumerate(protocol.series.speeds_mm_s):
        # A constant-velocity insertion must be at speed when the tip meets the gel: ramp distance v²/2a ≤ stand-off.
        ramp = v * v / (2.0 * accel)
        if ramp > standoff:
            p.add(f"series.speeds_mm_s[{i}]", v,
                  f"needs {ramp:.1f} mm to reach speed at insertion.acceleration_mm_s2 = {accel}, more than the "
                  f"stand-off", f"≤ {(2.0 * accel * standoff) ** 0.5:.1f} mm/s, or raise approach.standoff_mm / "
                  f"insertion.acceleration_mm_s2")
    if protocol.approach.clearance_mm < standoff:
        p.add("approach.clearance_mm", protocol.approach.clearance_mm, "below the stand-off",
              f"≥ approach.standoff_mm = {standoff} mm")


def _check_sites(protocol: Protocol, rig: RigConfig, p: Problems) -> None:
    sites = protocol.sites
    n = protocol.n_trials
    if n > len(sites):
        s = protocol.series
        p.add("series", f"{len(s.speeds_mm_s)} speeds × {len(s.depths_mm)} depths × {s.repeats} repeats = {n} "
                        f"trials", f"needs {n} fresh entry sites, the protocol has {len(sites)}",
              f"at most {len(sites)} trials, or add more sites entries")
    names: dict[str, int] = {}
    ws = effective_workspace(protocol, rig)
    top = max(s.surface[2] for s in sites)
    travel_z = top + protocol.approach.clearance_mm / 1000.0
    for i, site in enumerate(sites):
        if site.name in names:
            p.add(f"sites[{i}].name", site.name, f"same name as sites[{names[site.name]}]", "unique names")
        names.setdefault(site.name, i)
        x, y, z = site.surface
        deepest = z - protocol.limits.max_depth_mm / 1000.0
        for label, point in (("surface", (x, y, z)), ("travel height above it", (x, y, travel_z)),
                             ("deepest allowed tip position", (x, y, deepest))):
            if not ws.contains(point):
                p.add(f"sites[{i}].surface", list(site.surface), f"the {label} {_fmt_point(point)} is outside the "
                      "workspace", f"x in {list(ws.x)}, y in {list(ws.y)}, z in {list(ws.z)} m")
                break
    for i, a in enumerate(sites):
        for j in range(i):
            b = sites[j]
            if (a.volume or a.name) != (b.volume or b.name):
                continue
            gap_mm = 1000.0 * sum((u - v) ** 2 for u, v in zip(a.surface, b.surface, strict=True)) ** 0.5
            if gap_mm < MIN_SITE_SPACING_MM:
                p.add(f"sites[{i}].surface", list(a.surface),
                      f"only {gap_mm:.1f} mm from sites[{j}] in the same gel volume: not fresh gel",
                      f"≥ {MIN_SITE_SPACING_MM} mm apart")


def _fmt_point(point: tuple[float, float, float]) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in point) + ") m"


def check_operator(protocol: Protocol, operator: str | None, notes: str | None, source: str) -> None:
    """Refuse to start a run without the metadata the protocol requires.

    :raises ConfigError: naming what is missing and how to give it.
    """
    p = Problems(source)
    if protocol.metadata.require_operator and not (operator or "").strip():
        p.add("metadata.require_operator", True, "this protocol needs the operator's name", "--operator NAME")
    for option, text, limit in (("--operator", operator or "", 200), ("--notes", notes or "", 5000)):
        # Both are copied into every recording: bounded, and printable (a newline is fine in notes only).
        bad = [c for c in text if ord(c) < 32 and not (option == "--notes" and c in "\n\t")]
        if len(text) > limit or bad:
            p.add(option, text, "too long" if len(text) > limit else "contains control characters",
                  f"at most {limit} printable characters")
    if protocol.metadata.require_notes and not (notes or "").strip():
        p.add("metadata.require_notes", True, "this protocol needs run notes", "--notes TEXT")
    p.raise_if_any("missing run metadata")


def load_and_check(path: str | Path, rig: RigConfig) -> Protocol:
    """Load a protocol file and run every check against ``rig``: the one call before anything moves.

    :raises ConfigError: naming the file, each bad field, its value and the allowed range.
    """
    protocol = load_protocol(path)
    check_protocol(protocol, rig, str(path))
    return protocol
