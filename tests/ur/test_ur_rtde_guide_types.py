"""The RTDE double types every output the driver subscribes to as UR's RTDE guide does (not as our shared table says:
driver and double both read that table, so a wrong entry there would pass every round trip), and the values it
streams decode with those types.  A raw client on a real socket; the expected types are the guide's own list
(shared/reference/ur-protocols.md, "Most used outputs")."""

from __future__ import annotations

import socket

from pcnl_rig.drivers.ur import rtde_codec as c
from pcnl_rig.drivers.ur.control_program import ProgramLayout
from pcnl_rig.drivers.ur.ur5 import STATE_OUTPUTS
from pcnl_rig.sim_doubles.ur import URControllerDouble

#: From UR's RTDE guide.
GUIDE_OUTPUT_TYPES = {
    "timestamp": "DOUBLE", "actual_q": "VECTOR6D", "actual_qd": "VECTOR6D", "target_q": "VECTOR6D",
    "actual_TCP_pose": "VECTOR6D", "actual_TCP_speed": "VECTOR6D", "actual_TCP_force": "VECTOR6D",
    "target_TCP_pose": "VECTOR6D", "target_TCP_speed": "VECTOR6D", "robot_mode": "INT32", "safety_mode": "INT32",
    "safety_status": "INT32", "runtime_state": "UINT32", "robot_status_bits": "UINT32",
    "safety_status_bits": "UINT32", "speed_scaling": "DOUBLE", "joint_mode": "VECTOR6INT32",
    "actual_digital_input_bits": "UINT64",
}
GUIDE_REGISTER_TYPES = {"int": "INT32", "double": "DOUBLE"}


def _expected(name: str) -> str:
    if name in GUIDE_OUTPUT_TYPES:
        return GUIDE_OUTPUT_TYPES[name]
    kind = name.split("_")[1]  # input_int_register_24 / output_double_register_30
    return GUIDE_REGISTER_TYPES[kind]


class _Client:
    def __init__(self, d: URControllerDouble) -> None:
        self.sock = socket.create_connection((d.host, d.rtde_port), timeout=5)
        self.framer = c.Framer()
        self.frames: list[tuple[int, bytes]] = []
        assert self.ask(c.RequestProtocolVersion(2)) == c.ProtocolVersionReply(True)

    def next(self, msg_type: int) -> c.Message:
        while True:
            for i, (t, p) in enumerate(self.frames):
                if t == msg_type:
                    del self.frames[: i + 1]
                    return c.decode_from_controller(t, p, 2)
            chunk = self.sock.recv(65536)
            assert chunk, "the double closed the connection"
            self.frames += self.framer.feed(chunk)

    def ask(self, msg: c.Message) -> c.Message:
        raw = c.encode(msg, 2)
        self.sock.sendall(raw)
        return self.next(raw[2])


def test_the_drivers_state_outputs_are_typed_as_the_guide_says() -> None:
    layout = ProgramLayout()
    names = tuple(dict.fromkeys((*STATE_OUTPUTS, *GUIDE_OUTPUT_TYPES, *layout.output_names())))
    with URControllerDouble(frequency_hz=125.0) as d:
        cl = _Client(d)
        reply = cl.ask(c.SetupOutputs(names, 125.0))
        assert isinstance(reply, c.SetupReply) and reply.recipe_id == 1
        assert dict(zip(names, reply.types, strict=True)) == {n: _expected(n) for n in names}
        inputs = layout.input_names()
        got = cl.ask(c.SetupInputs(inputs))
        assert isinstance(got, c.SetupReply)
        assert dict(zip(inputs, got.types, strict=True)) == {n: _expected(n) for n in inputs}
        # The streamed package has exactly the size those types give, and decodes to in-range values.
        assert cl.ask(c.Start()) == c.ControlReply(c.CONTROL_PACKAGE_START, True)
        pkg = cl.next(c.DATA_PACKAGE)
        assert isinstance(pkg, c.DataPackage)
        values = dict(zip(names, c.Recipe(names, reply.types, 1).unpack(pkg.data), strict=True))
        assert values["runtime_state"] in range(6) and values["safety_mode"] in range(1, 14)  # type: ignore[operator]
        cl.sock.close()
