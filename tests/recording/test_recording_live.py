"""Live views: a plain WebSocket client receives the force and pose channels from the Foxglove server during a run,
and every live server listens on 127.0.0.1 only (checked in the kernel's socket table)."""

from __future__ import annotations

import asyncio
import base64
import json
import logging
import socket
import struct
import threading
import time
from pathlib import Path

import pytest
import websockets

from pcnl_rig.recording import Recorder
from pcnl_rig.recording import topics as t
from pcnl_rig.recording.foxglove_live import FoxgloveLive
from pcnl_rig.recording.protobuf_frames import decode_columns
from pcnl_rig.recording.rerun_sink import RerunSink
from pcnl_rig.records import Pose, RobotState, Wrench, WrenchSample
from pcnl_rig.timebase import monotonic_ns

_TCP_LISTEN = "0A"


def listening_addresses(port: int) -> list[str]:
    """Local addresses in LISTEN state on ``port``, from /proc/net/tcp and tcp6 (the kernel's socket table)."""
    found: list[str] = []
    for table, family in (("/proc/net/tcp", socket.AF_INET), ("/proc/net/tcp6", socket.AF_INET6)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            addr_hex, port_hex = fields[1].split(":")
            if int(port_hex, 16) != port or fields[3] != _TCP_LISTEN:
                continue
            raw = bytes.fromhex(addr_hex)
            # The kernel prints the address as 32-bit words in host (little-endian) order.
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            found.append(socket.inet_ntop(family, raw))
    return found


def stops_listening(port: int, timeout_s: float = 30.0) -> bool:
    """Wait (bounded) for a server's listening socket to go: servers close it from their own thread."""
    deadline = time.monotonic() + timeout_s
    while listening_addresses(port):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


class SimulatedRun:
    """Rig-rate data into a recorder from a thread (500 Hz wrench, 125 Hz robot state), until stopped."""

    def __init__(self, rec: Recorder) -> None:
        self.rec = rec
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        i = 0
        while not self.stop.wait(0.002):
            now = monotonic_ns()
            self.rec.record_wrench(WrenchSample(now, Wrench(0.1, 0.2, 1.0 + i)), Wrench(float(i), 0.0, -2.5))
            if i % 4 == 0:
                self.rec.record_robot_state(RobotState(now, now / 1e9, Pose(0.4, 0.1, 0.3 - 1e-5 * i, 0.0, 3.1, 0.0)))
            i += 1

    def __enter__(self) -> SimulatedRun:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(30)


async def _receive(port: int, topics: list[str], want: int, listening: list[str] | None = None,
                   ) -> tuple[dict[str, dict], dict[str, list[bytes]]]:
    """Connect as Foxglove does, subscribe to ``topics``, collect ``want`` messages of each.

    :param listening: filled with the server's listening addresses once connected (while it certainly serves: a
        short run may have ended and closed it by the time the messages are in, on a busy machine).
    """
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
        if listening is not None:
            listening[:] = listening_addresses(port)
        channels: dict[str, dict] = {}
        got: dict[str, list[bytes]] = {topic: [] for topic in topics}
        by_sub: dict[int, str] = {}
        while any(len(v) < want for v in got.values()):
            msg = await asyncio.wait_for(ws.recv(), 60)  # bounds a hang only
            if isinstance(msg, str):
                op = json.loads(msg)
                if op["op"] == "advertise":
                    for ch in op["channels"]:
                        channels[ch["topic"]] = ch
                    subs = [{"id": k, "channelId": channels[topic]["id"]} for k, topic in enumerate(topics)
                            if topic in channels]
                    by_sub = {s["id"]: topics[s["id"]] for s in subs}
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif msg[0] == 0x01:  # messageData: opcode, subscription id, log time, payload
                sub_id, _log_time = struct.unpack_from("<IQ", msg, 1)
                got[by_sub[sub_id]].append(bytes(msg[13:]))
        return channels, got


def test_a_websocket_client_receives_force_and_pose_live_from_a_localhost_only_server(tmp_path: Path) -> None:
    with FoxgloveLive(port=0) as live:
        assert listening_addresses(live.port) == ["127.0.0.1"]
        with Recorder(tmp_path / "live.mcap", run_start={"run_id": "live"}, view=live) as rec, SimulatedRun(rec):
            channels, got = asyncio.run(_receive(live.port, [t.FT300_WRENCH, t.UR_TCP_POSE], 20))
            rec.stop("success", "")
    force = [json.loads(p)["force"] for p in got[t.FT300_WRENCH]]
    assert all(f["z"] == -2.5 for f in force) and [f["x"] for f in force] == sorted(f["x"] for f in force)
    pose_ch = channels[t.UR_TCP_POSE]
    assert pose_ch["schemaName"] == "foxglove.PoseInFrame" and pose_ch["encoding"] == "protobuf"
    cols = decode_columns("foxglove.PoseInFrame", base64.b64decode(pose_ch["schema"]), got[t.UR_TCP_POSE])
    assert "_undecodable" not in cols and set(cols["pose.position.x"]) == {0.4} and set(cols["frame_id"]) == {"base"}
    assert channels[t.FT300_WRENCH]["schemaName"] == "pcnl.Wrench" and t.LOG in channels
    assert stops_listening(live.port)  # stopped with the series


def test_binding_elsewhere_is_explicit_and_warned(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING), FoxgloveLive(host="0.0.0.0", port=0) as live:
        assert listening_addresses(live.port) == ["0.0.0.0"]
    assert any("anyone who can reach this machine" in r.getMessage() for r in caplog.records)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_the_rerun_live_server_listens_on_localhost_only(tmp_path: Path) -> None:
    port = _free_port()
    with RerunSink(serve=True, port=port) as sink:
        sink.start(run_id="live-rerun")
        assert sink.url == f"rerun+http://127.0.0.1:{port}/proxy"
        assert listening_addresses(port) == ["127.0.0.1"]
        sink.add_wrench(monotonic_ns(), Wrench(1.0, 2.0, 3.0))
        sink.flush()
    assert stops_listening(port)  # the headless server is ours: stopped with the sink


def _short_protocol(tmp_path: Path) -> Path:
    """The shipped depth series, cut to one shallow trial so the simulated run takes seconds."""
    from pcnl_rig.experiment.demo import DEMO_PROTOCOL

    text = DEMO_PROTOCOL.read_text(encoding="utf-8")
    assert "depths_mm = [50.0, 100.0, 150.0]" in text
    path = tmp_path / "short.toml"
    path.write_text(text.replace("depths_mm = [50.0, 100.0, 150.0]", "depths_mm = [15.0]"), encoding="utf-8")
    return path


@pytest.mark.timeout(240)
def test_the_demo_serves_a_simulated_run_live_to_a_websocket_client(tmp_path: Path) -> None:


    from pcnl_rig.experiment.demo import run_demo
    from pcnl_rig.recording.live import LiveOptions

    port = _free_port()
    outcome: dict[str, object] = {}

    def demo() -> None:
        try:
            outcome["result"] = run_demo(tmp_path / "runs", protocol_path=_short_protocol(tmp_path),
                                         live=LiveOptions("foxglove", port=port))
        except BaseException as err:  # reported by the test thread
            outcome["error"] = err

    runner = threading.Thread(target=demo, daemon=True)
    runner.start()

    async def client() -> tuple[dict[str, dict], dict[str, list[bytes]]]:
        deadline = time.monotonic() + 120  # the simulated rig takes a while to start on a busy machine
        while True:
            try:
                return await _receive(port, [t.FT300_WRENCH, t.UR_TCP_POSE], 20, listening)
            except OSError:
                if time.monotonic() > deadline or not runner.is_alive():
                    raise
                await asyncio.sleep(0.05)

    listening: list[str] = []
    channels, got = asyncio.run(client())
    assert listening == ["127.0.0.1"]
    runner.join(200)
    assert "error" not in outcome, outcome.get("error")
    force_z = [json.loads(p)["force"]["z"] for p in got[t.FT300_WRENCH]]
    assert len(force_z) >= 20 and all(isinstance(v, float) for v in force_z)
    cols = decode_columns("foxglove.PoseInFrame", base64.b64decode(channels[t.UR_TCP_POSE]["schema"]),
                          got[t.UR_TCP_POSE])
    assert "_undecodable" not in cols and len(cols["pose.position.z"]) >= 20
    assert stops_listening(port)  # the demo stops its server when the series ends
