"""Topic names, schema names and channel metadata of a pcnl-rig recording.

One channel per topic, one JSON schema per message type.  The field names are chosen so Foxglove's Plot panel plots
them by message path (``/ft300/wrench.force.z``) and so the loader's flattened columns read the same (``force.z``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

UR_STATE = "/ur/state"
UR_TCP_POSE = "/ur/tcp_pose"
FT300_WRENCH_RAW = "/ft300/wrench_raw"
FT300_WRENCH = "/ft300/wrench"
NEEDLE = "/needle"
MODEL_PREDICTION = "/model/prediction"
EVENTS = "/experiment/events"
LOG = "/log"

#: Metadata record names.
RUN_START = "run_start"
RUN_STOP = "run_stop"

#: Event kinds on ``/experiment/events``.
EVENT_KINDS = ("phase", "command", "safety_trip", "note")

#: Frame names used in payloads (``frame_id``).
FRAME_BASE = "base"
FRAME_SENSOR = "ft300"
FRAME_TOOL = "tool"


@dataclass(frozen=True, slots=True)
class TopicSpec:
    """How one topic is written: its schema name and the channel metadata (units, frames, meaning)."""

    topic: str
    schema_name: str
    description: str
    metadata: dict[str, str] = field(default_factory=dict)
    #: "json" (JSON schema) or "protobuf" (Foxglove's well-known schemas, which rerun's MCAP reader decodes).
    encoding: str = "json"


TOPICS: dict[str, TopicSpec] = {
    spec.topic: spec
    for spec in (
        TopicSpec(UR_STATE, "pcnl.RobotState",
                  "UR5 RTDE state package, stamped at the controller's sample time (on the host clock)",
                  {"frame_id": FRAME_BASE, "units": "tcp_pose: m, rad (rotation vector); tcp_speed: m/s, rad/s; "
                   "q: rad; qd: rad/s; controller_time_s: s (controller uptime); t_mono_ns: host monotonic ns",
                   "source": "rtde"}),
        TopicSpec(UR_TCP_POSE, "foxglove.PoseInFrame", "TCP pose in the robot base frame (for a 3-D view)",
                  {"frame_id": FRAME_BASE, "units": "position: m; orientation: unit quaternion (x, y, z, w)",
                   "t_mono_ns": "in /ur/state at the same log_time (PoseInFrame has no field for it)"},
                  encoding="protobuf"),
        TopicSpec(FT300_WRENCH_RAW, "pcnl.Wrench", "FT300 wrench as received (sensor frame, bias not removed)",
                  {"frame_id": FRAME_SENSOR, "units": "force: N; torque: N·m; t_mono_ns: host monotonic ns"}),
        TopicSpec(FT300_WRENCH, "pcnl.Wrench", "FT300 wrench with the zero offset removed",
                  {"frame_id": FRAME_SENSOR, "units": "force: N; torque: N·m; t_mono_ns: host monotonic ns"}),
        TopicSpec(NEEDLE, "pcnl.Needle", "needle tip depth below the gel surface, velocity and axial force",
                  {"frame_id": FRAME_TOOL, "units": "depth_mm: mm; velocity_mm_s: mm/s; axial_force_n: N; "
                   "t_mono_ns: host monotonic ns", "sign": "depth positive into the gel, force positive resisting"}),
        TopicSpec(MODEL_PREDICTION, "pcnl.ModelPrediction", "the needle–tissue model's live prediction",
                  {"frame_id": FRAME_TOOL, "units": "depth_mm: mm; axial_force_n: N; other fields as named"}),
        TopicSpec(EVENTS, "pcnl.ExperimentEvent", "experiment events: phases, commands, safety trips, notes",
                  {"kinds": ",".join(EVENT_KINDS)}),
        TopicSpec(LOG, "foxglove.Log", "log records of the rig software",
                  {"levels": "0 UNKNOWN, 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"}, encoding="protobuf"),
    )
}
