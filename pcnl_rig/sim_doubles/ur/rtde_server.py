"""The double's RTDE server: protocol versions 1 and 2, recipes, input ownership, streaming from the control loop.

Setup requests are answered as UR's RTDE guide specifies, and a request the guide rules out is refused the way the
guide says a refusal looks, never clamped into something that works:

- output frequency: "must be between 1 and 500 Hz" (125 on a CB3) and "the output rate will be according to
  floor(500 / frequency)": a package every floor(base / f)-th cycle, so 200 Hz streams at 250 Hz and 300 Hz at
  500 Hz.  A frequency outside the range, or not a number, gets output recipe id 0 (the guide's "invalid recipe")
  with the variables' types, as for a ``NOT_FOUND`` name.
- names: a ``NOT_FOUND`` type for a name the controller does not know, ``IN_USE`` for an input another client (or a
  fieldbus adapter) holds; either makes the recipe id 0.
- "a maximum limit of 2048 bytes to represent the list of inputs/outputs field names": a longer list gets recipe
  id 0 (protocol 1 outputs, which have no recipe id: every type ``NOT_FOUND``).
- input recipe ids run from 1 to 255 ("0 is reserved"); a 256th recipe is refused with id 0.
UNVERIFIED (no public source shows a controller's bytes for these): whether a controller also sends a text message
with a refusal.  The double sends none during setup, because clients that read exactly one reply per request would
take it for the reply.

A malformed request (a payload too short for its type, a data package for an unknown recipe or of the wrong size,
an unknown message type) is answered with an error text message and otherwise ignored; only a frame whose size
field is smaller than the header ends the connection, since the stream can no longer be framed.  Nothing a client
sends ends the server's thread with a traceback.
"""

from __future__ import annotations

import contextlib
import logging
import math
import socket
import threading
from dataclasses import dataclass, field

from pcnl_rig.drivers.ur import rtde_codec as c
from pcnl_rig.drivers.ur.rtde_variables import INPUT_VARIABLES, OUTPUT_VARIABLES, UPPER_REGISTER_RANGE
from pcnl_rig.errors import DecodeError, ProtocolError
from pcnl_rig.sim_doubles.ur.arm import SimArm
from pcnl_rig.sim_doubles.ur.netutil import ClientServer, Writer

log = logging.getLogger(__name__)

_ZERO = {"DOUBLE": 0.0, "UINT32": 0, "INT32": 0, "UINT64": 0, "UINT8": 0, "BOOL": False, "VECTOR3D": (0.0,) * 3,
         "VECTOR6D": (0.0,) * 6, "VECTOR6INT32": (0,) * 6, "VECTOR6UINT32": (0,) * 6}
#: The most recipes of one kind a client can hold (recipe id 0 is reserved for "invalid").
MAX_RECIPES = 255
#: What a variable reads when the double does not simulate it.
DEFAULTS: dict[str, object] = {name: _ZERO[t] for name, t in OUTPUT_VARIABLES.items()}


@dataclass
class OutputRecipe:
    recipe: c.Recipe
    every: int  # send every n-th control cycle


@dataclass
class Session:
    """One RTDE client connection."""

    writer: Writer
    version: int = 1
    outputs: dict[int, OutputRecipe] = field(default_factory=dict)
    inputs: dict[int, c.Recipe] = field(default_factory=dict)
    streaming: bool = False
    held: list[bytes] = field(default_factory=list)
    hold_cycles: int = 0


def _register_index(name: str) -> int | None:
    for prefix in ("input_int_register_", "input_double_register_"):
        if name.startswith(prefix):
            return int(name[len(prefix):])
    return None


class RTDEServer(ClientServer):
    """Serves RTDE on ``host:port``; :meth:`publish` is called by the control loop once per cycle.

    :param base_hz: the controller's own cycle rate (125 on a CB3, 500 on an e-Series).
    :param version: the controller version reported by ``v``.
    """

    def __init__(self, arm: SimArm, host: str, port: int, base_hz: float, version: tuple[int, int, int, int],
                 fieldbus_registers: bool = False, protocols: tuple[int, ...] = (1, 2)) -> None:
        self.arm = arm
        self.base_hz = base_hz
        self.version = version
        self.fieldbus_registers = fieldbus_registers
        self.protocols = protocols
        #: Cycles whose packages were held back by the late-package fault (sent later with a newer one).
        self.held_cycles = 0
        self.sessions: list[Session] = []
        self._lock = threading.Lock()
        self._owners: dict[str, Session] = {}
        super().__init__(host, port, "rtde")

    def drop_all(self) -> None:
        """Close every client connection (fault injection, shutdown)."""
        with self._lock:
            sessions = list(self.sessions)
        for s in sessions:
            s.writer.close()

    # --- per client --------------------------------------------------------------------------------------------

    def _serve(self, sock: socket.socket) -> None:
        session = Session(Writer(sock))
        with self._lock:
            self.sessions.append(session)
        framer = c.Framer()
        try:
            while not session.writer.closed:
                try:
                    chunk = sock.recv(65536)
                except OSError:
                    break
                if not chunk:
                    break
                for msg_type, payload in framer.feed(chunk):
                    try:
                        self._handle(session, msg_type, payload)
                    except (DecodeError, ProtocolError) as err:
                        # A malformed request: say so and go on (the framing is intact).
                        log.info("RTDE double: bad request %r from a client: %s", chr(msg_type), err)
                        self._reply(session, c.TextMessage(f"RTDE: {err}", "RTDE", c.LEVEL_ERROR))
        except DecodeError as err:
            log.warning("RTDE double: dropping a client whose stream cannot be framed: %s", err)
        except Exception:  # a bug of the double must still not take the server down: drop this client only
            log.exception("RTDE double: dropping a client after an internal error")
        finally:
            session.writer.close()
            with self._lock:
                if session in self.sessions:
                    self.sessions.remove(session)
                for name in [n for n, s in self._owners.items() if s is session]:
                    del self._owners[name]
            with contextlib.suppress(OSError):
                sock.close()

    def _reply(self, session: Session, msg: c.Message) -> None:
        session.writer.send(c.encode(msg, session.version))

    def _handle(self, session: Session, msg_type: int, payload: bytes) -> None:
        msg = c.decode_from_client(msg_type, payload, session.version)
        if isinstance(msg, c.RequestProtocolVersion):
            ok = msg.version in self.protocols
            if ok:
                session.version = msg.version
            self._reply(session, c.ProtocolVersionReply(ok))
        elif isinstance(msg, c.GetURControlVersion):
            self._reply(session, c.URControlVersion(*self.version))
        elif isinstance(msg, c.SetupOutputs):
            # The limit is on the name list as sent (after v2's 8-byte frequency), trailing commas and all.
            self._setup_outputs(session, msg, len(payload) - (8 if msg.frequency is not None else 0))
        elif isinstance(msg, c.SetupInputs):
            self._setup_inputs(session, msg, len(payload))
        elif isinstance(msg, c.Start):
            session.streaming = bool(session.outputs)
            self._reply(session, c.ControlReply(c.CONTROL_PACKAGE_START, session.streaming))
        elif isinstance(msg, c.Pause):
            session.streaming = False
            self._reply(session, c.ControlReply(c.CONTROL_PACKAGE_PAUSE, True))
        elif isinstance(msg, c.DataPackage):
            recipe = session.inputs.get(msg.recipe_id or 0)
            if recipe is None:
                raise ProtocolError(f"input package for unknown recipe id {msg.recipe_id}")
            values = recipe.unpack(msg.data)  # DecodeError (wrong size) → an error message, the package ignored
            with self.arm.lock:
                self.arm.write_inputs(recipe.names, values)
        elif isinstance(msg, c.TextMessage):
            log.info("RTDE client says: %s", msg.message)

    def _setup_outputs(self, session: Session, msg: c.SetupOutputs, names_bytes: int) -> None:
        types = tuple(OUTPUT_VARIABLES.get(n, c.NOT_FOUND) for n in msg.names)
        fits = names_bytes <= c.MAX_NAMES_BYTES
        ok = bool(msg.names) and c.NOT_FOUND not in types and fits
        if session.version == 1:
            # Protocol 1 has one output recipe, no frequency and no recipe id: NOT_FOUND is its only refusal.
            if not fits:
                types = (c.NOT_FOUND,) * len(msg.names)
            if ok:
                session.outputs = {0: OutputRecipe(c.Recipe(msg.names, types, None), 1)}
            self._reply(session, c.SetupReply(c.CONTROL_PACKAGE_SETUP_OUTPUTS, None, types))
            return
        freq = msg.frequency
        assert freq is not None
        freq_ok = math.isfinite(freq) and 1.0 <= freq <= self.base_hz
        rid = 0
        if ok and freq_ok and len(session.outputs) < MAX_RECIPES:
            rid = len(session.outputs) + 1
            every = math.floor(self.base_hz / freq)  # the guide's floor(500 / frequency)
            session.outputs[rid] = OutputRecipe(c.Recipe(msg.names, types, rid), every)
        elif not freq_ok:
            log.info("RTDE double: output frequency %r refused (allowed 1 to %g Hz)", freq, self.base_hz)
        self._reply(session, c.SetupReply(c.CONTROL_PACKAGE_SETUP_OUTPUTS, rid, types))

    def _setup_inputs(self, session: Session, msg: c.SetupInputs, names_bytes: int) -> None:
        types: list[str] = []
        with self._lock:
            for name in msg.names:
                t = INPUT_VARIABLES.get(name, c.NOT_FOUND)
                idx = _register_index(name)
                owner = self._owners.get(name)
                held = owner is not None and owner is not session and not owner.writer.closed
                fieldbus = self.fieldbus_registers and idx is not None and idx not in UPPER_REGISTER_RANGE
                if t != c.NOT_FOUND and (held or fieldbus):
                    t = c.IN_USE
                types.append(t)
            ok = (bool(msg.names) and c.NOT_FOUND not in types and c.IN_USE not in types
                  and names_bytes <= c.MAX_NAMES_BYTES and len(session.inputs) < MAX_RECIPES)
            rid = 0
            if ok:
                rid = len(session.inputs) + 1
                session.inputs[rid] = c.Recipe(msg.names, types, rid)
                for name in msg.names:
                    self._owners[name] = session
        self._reply(session, c.SetupReply(c.CONTROL_PACKAGE_SETUP_INPUTS, rid, tuple(types)))

    # --- streaming (control loop) ------------------------------------------------------------------------------

    def publish(self, cycle: int, values: dict[str, object], messages: list[c.TextMessage], send: bool,
                hold_back: int) -> None:
        """Send this cycle's packages to every streaming client.

        :param send: False while the stream is stalled (fault injection).
        :param hold_back: > 0 to hold this cycle's packages back for that many cycles (late packages).
        """
        with self._lock:
            sessions = [s for s in self.sessions if s.streaming]
        for s in sessions:
            out = bytearray()
            for m in messages:
                out += c.encode(m, s.version)
            if send:
                for orec in s.outputs.values():
                    if cycle % orec.every:
                        continue
                    r = orec.recipe
                    row = [values[n] for n in r.names]
                    out += c.encode(c.DataPackage(r.recipe_id, r.pack(row)), s.version)  # type: ignore[arg-type]
            if hold_back > 0 and s.hold_cycles == 0:
                s.hold_cycles = hold_back
            if s.hold_cycles > 0:
                s.held.append(bytes(out))
                s.hold_cycles -= 1
                self.held_cycles += 1
                continue
            if s.held:
                out = bytearray(b"".join(s.held)) + out
                s.held.clear()
            if out:
                s.writer.send(bytes(out))
