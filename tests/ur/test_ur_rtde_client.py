"""The production RTDE client against the controller double, over real sockets."""

from __future__ import annotations

import itertools
import logging
import socket
import threading
import time

import pytest
from waits import wait_until

from pcnl_rig.drivers.ur import rtde_codec as c
from pcnl_rig.drivers.ur.rtde_client import RTDEClient, RTDEPackage
from pcnl_rig.errors import DeviceFault, RigConnectionError, RigTimeoutError
from pcnl_rig.sim_doubles.ur import URControllerDouble, URFaults
from pcnl_rig.timebase import monotonic_ns

OUTPUTS = ("actual_TCP_pose", "actual_q", "robot_mode", "safety_mode", "runtime_state")


def _collect(client: RTDEClient, n: int) -> list[RTDEPackage]:
    got: list[RTDEPackage] = []
    done = threading.Event()

    def on(pkg: RTDEPackage) -> None:
        got.append(pkg)
        if len(got) >= n:
            done.set()

    client.on_package = on
    assert done.wait(10), f"only {len(got)} packages"
    client.on_package = None
    return got[:n]


@pytest.mark.parametrize(("hz", "major"), [(125.0, 3), (500.0, 5)])
def test_setup_and_stream_at_controller_rate(hz: float, major: int) -> None:
    with URControllerDouble(frequency_hz=hz) as d, RTDEClient("127.0.0.1", d.rtde_port, outputs=OUTPUTS,
                                                             frequency_hz=hz) as client:
        assert client.protocol_version == 2
        assert client.controller_version is not None and client.controller_version[0] == major
        pkgs = _collect(client, 100)
        stamps = [p.controller_time_s for p in pkgs]
        steps = [b - a for a, b in itertools.pairwise(stamps)]
        # Every package is a whole number of controller cycles after the previous, and the client missed none the
        # double sent: gaps only where the double itself skipped cycles (descheduled on a busy machine).
        cycles = [s * hz for s in steps]
        assert all(abs(n - round(n)) < 1e-6 and round(n) >= 1 for n in cycles)
        assert sum(round(n) - 1 for n in cycles) <= d.overruns
        assert pkgs[-1].values["robot_mode"] == 7 and len(pkgs[-1].values["actual_q"]) == 6  # type: ignore
        assert client.clock.ready
        # Host receipt time maps back onto the controller clock to within a few ms.
        assert abs(client.clock.to_host_ns(stamps[-1]) - pkgs[-1].t_mono_ns) < 20e6


def test_lower_frequency_on_e_series_decimates(double: URControllerDouble) -> None:
    with RTDEClient("127.0.0.1", double.rtde_port, outputs=OUTPUTS, frequency_hz=125.0) as client:
        pkgs = _collect(client, 20)
        steps = [round((b.controller_time_s - a.controller_time_s) * 500) for a, b in itertools.pairwise(pkgs)]
        # Every 4th cycle of the 500 Hz controller (a multiple of 4 only where the double itself overran).
        assert all(s % 4 == 0 for s in steps)
        assert steps.count(4) >= len(steps) - 1 - double.overruns // 4


def test_cb3_refuses_500_hz_before_asking() -> None:
    with URControllerDouble(frequency_hz=125.0) as d, pytest.raises(DeviceFault, match="at most 125 Hz"):
        RTDEClient("127.0.0.1", d.rtde_port, outputs=OUTPUTS, frequency_hz=500.0).connect()


def test_unknown_names_are_all_listed(double: URControllerDouble) -> None:
    client = RTDEClient("127.0.0.1", double.rtde_port, outputs=("actual_TCP_pose", "actual_tcp_pose", "bogus_x"))
    with pytest.raises(DeviceFault) as info:
        client.connect()
    assert "actual_tcp_pose, bogus_x" in str(info.value)
    assert "'actual_TCP_pose'" not in str(info.value)


def test_inputs_in_use_by_another_client_name_the_register(double: URControllerDouble) -> None:
    inputs = ("input_int_register_30", "input_double_register_31")
    with RTDEClient("127.0.0.1", double.rtde_port, outputs=OUTPUTS, inputs=inputs):
        second = RTDEClient("127.0.0.1", double.rtde_port, outputs=OUTPUTS, inputs=inputs, reconnect=False)
        with pytest.raises(DeviceFault, match="input_int_register_30, input_double_register_31 are in use"):
            second.connect()


def test_fieldbus_registers_in_use_suggest_the_upper_range() -> None:
    with URControllerDouble(faults=URFaults(fieldbus_registers=True)) as d:
        client = RTDEClient("127.0.0.1", d.rtde_port, outputs=OUTPUTS, inputs=("input_int_register_3",))
        with pytest.raises(DeviceFault, match=r"input_int_register_3 .*upper range \(robot.register_base = 24"):
            client.connect()
        # The upper range is free.
        with RTDEClient("127.0.0.1", d.rtde_port, outputs=OUTPUTS, inputs=("input_int_register_24",)) as ok:
            ok.send_inputs([7])
            # The double applies inputs on its own thread: a package sent after ours is no proof it read them.
            wait_until(lambda: d.arm.input_ints[24] == 7, what="the controller to apply the input")


def test_inputs_reach_the_controller(double: URControllerDouble) -> None:
    inputs = ("input_int_register_24", "input_double_register_24")
    outputs = (*OUTPUTS, "input_int_register_24", "input_double_register_24")
    with RTDEClient("127.0.0.1", double.rtde_port, outputs=outputs, inputs=inputs, frequency_hz=500) as client:
        client.send_inputs([41, 0.25])
        t = monotonic_ns()
        for _ in range(50):
            pkg = client.wait_for_package(t, 5)
            t = pkg.t_mono_ns
            if pkg.values["input_int_register_24"] == 41:
                break
        assert pkg.values["input_int_register_24"] == 41 and pkg.values["input_double_register_24"] == 0.25


def test_unreachable_controller_names_the_address() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # bound, not listening: connection refused
        with pytest.raises(RigConnectionError, match=f"127.0.0.1:{port}"):
            RTDEClient("127.0.0.1", port, outputs=OUTPUTS, timeout_s=1).connect()


def test_stale_stream_is_reported_and_recovers(double: URControllerDouble) -> None:
    events: list[bool] = []
    went_stale = threading.Event()
    fresh_again = threading.Event()

    def on_stale(stale: bool) -> None:
        events.append(stale)
        (went_stale if stale else fresh_again).set()

    with RTDEClient("127.0.0.1", double.rtde_port, outputs=OUTPUTS, frequency_hz=500, on_stale=on_stale,
                    stale_cycles=10) as client:
        client.wait_for_package(0, 5)
        assert not client.stale
        double.stall_stream(0.5)
        assert went_stale.wait(5)
        assert client.stale
        assert fresh_again.wait(5)
        assert not client.stale
    assert events[:2] == [True, False]


def test_reconnect_after_drop_delivers_fresh_data(double: URControllerDouble) -> None:
    with RTDEClient("127.0.0.1", double.rtde_port, outputs=OUTPUTS, frequency_hz=500,
                    inputs=("input_int_register_24",)) as client:
        before = client.wait_for_package(0, 5)
        double.drop_connections()
        # A package read from the old link just after the drop is no proof: wait for the reconnect, then for data.
        wait_until(lambda: client.reconnects >= 1, what="the client to reconnect")
        after = client.wait_for_package(monotonic_ns(), 10)
        assert after.controller_time_s > before.controller_time_s
        # The input recipe was set up again too: inputs work after the reconnect.
        client.send_inputs([5])
        wait_until(lambda: double.arm.input_ints[24] == 5, what="the controller to apply the input")


def test_a_restarted_controller_is_timed_afresh() -> None:
    # A controller that restarts starts its uptime again: the old clock fit would date every new package by the
    # uptime it lost (here at least 3 s) too early.  Each package's stamp must stay just before its receipt.
    stamped: list[tuple[int, int]] = []  # (receipt, stamp) of the packages of the second controller
    first = URControllerDouble(frequency_hz=500.0, seed=3)
    with first:
        client = RTDEClient("127.0.0.1", first.rtde_port, outputs=OUTPUTS, frequency_hz=500)
        client.connect()
        start = client.wait_for_package(0, 5).controller_time_s
        wait_until(lambda: client.wait_for_package(0, 5).controller_time_s > start + 3.0,
                   what="the first controller to run 3 s")
    try:
        with URControllerDouble(frequency_hz=500.0, seed=4, rtde_port=first.rtde_port) as second:
            wait_until(lambda: client.reconnects >= 1, what="the client to reconnect to the restarted controller")
            client.on_package = lambda pkg: stamped.append((monotonic_ns(), pkg.t_mono_ns))
            wait_until(lambda: len(stamped) >= 200, what="200 packages from the restarted controller")
            client.on_package = None
            assert second.arm is not first.arm
    finally:
        client.close()
    lag_s = [(rx - stamp) / 1e9 for rx, stamp in stamped[:200]]
    assert min(lag_s) >= 0.0
    assert max(lag_s) < 1.5, f"packages dated up to {max(lag_s):.2f} s before their receipt"


def test_controller_text_messages_become_log_records(double: URControllerDouble,
                                                     caplog: pytest.LogCaptureFixture) -> None:
    texts: list[c.TextMessage] = []
    got = threading.Event()

    def on_text(msg: c.TextMessage) -> None:
        texts.append(msg)
        got.set()

    with caplog.at_level(logging.INFO, logger="pcnl_rig.ur.controller"), \
            RTDEClient("127.0.0.1", double.rtde_port, outputs=OUTPUTS, on_text=on_text) as client:
        client.wait_for_package(0, 5)
        with socket.create_connection(("127.0.0.1", double.secondary_port)) as s:
            s.sendall(b'textmsg("hello from the test")\n')
            assert got.wait(5)
    assert texts[0].message == "hello from the test" and texts[0].level == c.LEVEL_INFO
    assert any("hello from the test" in r.getMessage() for r in caplog.records)


def test_clock_fit_tracks_controller_drift() -> None:
    # The double's clock runs 2000 ppm slow: a controller second lasts 1.002 host seconds.
    with URControllerDouble(frequency_hz=500.0, clock_drift_ppm=2000.0) as d, \
            RTDEClient("127.0.0.1", d.rtde_port, outputs=OUTPUTS, frequency_hz=500) as client:
        _collect(client, 2000)  # 4 s: the fit estimates drift from pairs spanning at least 1 s, refit every 64
        # Host time per controller second = 1 + drift: 2000 ppm, within the jitter of a busy machine.
        assert 1000 < client.clock.drift_ppm < 3000


def test_falls_back_to_protocol_1_on_an_old_controller() -> None:
    with URControllerDouble(frequency_hz=125.0, rtde_protocols=(1,)) as d, \
            RTDEClient("127.0.0.1", d.rtde_port, outputs=OUTPUTS, inputs=("input_int_register_24",)) as client:
        assert client.protocol_version == 1
        pkgs = _collect(client, 5)
        assert pkgs[-1].values["robot_mode"] == 7
        client.send_inputs([9])
        wait_until(lambda: d.arm.input_ints[24] == 9, what="the controller to apply the input")


def test_pause_and_resume(double: URControllerDouble) -> None:
    with RTDEClient("127.0.0.1", double.rtde_port, outputs=OUTPUTS, frequency_hz=500) as client:
        client.wait_for_package(0, 5)
        client.pause()
        n = client.packages
        t = monotonic_ns()
        with pytest.raises(RigTimeoutError):
            client.wait_for_package(t, 0.3)
        assert client.packages <= n + 1 and not client.stale  # paused on purpose is not stale
        client.resume()
        assert client.wait_for_package(monotonic_ns(), 5).controller_time_s > 0


def test_an_input_send_that_cannot_finish_closes_the_link_and_reconnects(double: URControllerDouble,
                                                                         caplog: pytest.LogCaptureFixture) -> None:
    inputs = ("input_int_register_24", "input_double_register_24")
    outputs = (*OUTPUTS, "input_int_register_24")
    with RTDEClient("127.0.0.1", double.rtde_port, outputs=outputs, inputs=inputs, frequency_hz=500,
                    send_timeout_s=0.2) as client, caplog.at_level(logging.INFO):
        client.wait_for_package(0, 5)
        # The controller stops reading (its RTDE thread waits for the arm's lock): the socket buffers fill up,
        # until a package cannot go whole within the send deadline.
        with double.arm.lock:
            deadline = time.monotonic() + 60
            with pytest.raises(RigConnectionError) as info:
                while time.monotonic() < deadline:
                    client.send_inputs([1, 0.5])
            assert not client.connected  # at once: nobody else writes into the half-sent frame
        assert "connection was closed so that no later frame is misaligned" in str(info.value)
        assert "is being re-established" in str(info.value)
        t = monotonic_ns()
        client.wait_for_package(t, 10)
        assert client.reconnects >= 1
        # The double still works through the megabytes the old connection had buffered; wait until it is done.
        deadline = time.monotonic() + 60
        while len(double.rtde.sessions) > 1:
            assert time.monotonic() < deadline
            time.sleep(0.01)  # the double has no event for "old connection drained"
        client.send_inputs([4321, 0.25])
        t = monotonic_ns()
        for _ in range(200):
            pkg = client.wait_for_package(t, 5)
            t = pkg.t_mono_ns
            if pkg.values["input_int_register_24"] == 4321:
                break
        assert pkg.values["input_int_register_24"] == 4321
    # The double never saw a misaligned frame: every frame it read was whole and of the recipe's size.
    assert not [r for r in caplog.records if "bad request" in r.getMessage() or "cannot be framed" in r.getMessage()]


def test_urscript_send_to_a_controller_that_stopped_reading_times_out() -> None:
    from pcnl_rig.drivers.ur.urscript import URScriptSender

    # A peer that accepts and never reads: a hung controller.
    with socket.create_server(("127.0.0.1", 0)) as server:
        sender = URScriptSender("127.0.0.1", server.getsockname()[1], timeout_s=0.3)
        sender.connect()
        held, _ = server.accept()
        try:
            t0 = time.monotonic()
            with pytest.raises(RigConnectionError, match=r"sending the script failed \(the controller took no bytes "
                                                         r"for 0\.3 s\)"):
                sender.send("# padding\n" * 5_000_000)  # 50 MB: more than any socket buffer
            # Two attempts of 0.3 s each (plus reconnecting): bounded, never forever.
            assert time.monotonic() - t0 < 30
        finally:
            sender.close()
            held.close()


@pytest.mark.parametrize("freq", [float("nan"), 0.0, -125.0, 0.5])
def test_a_frequency_no_controller_takes_is_refused_with_the_range(double: URControllerDouble, freq: float) -> None:
    from pcnl_rig.errors import ConfigError

    with pytest.raises(ConfigError, match=r"allowed 1 to 500 Hz \(1 to 125 Hz on a CB3\); set robot.rtde_frequency_hz"):
        RTDEClient("127.0.0.1", double.rtde_port, outputs=OUTPUTS, frequency_hz=freq)


def test_a_name_list_over_2048_bytes_is_refused_before_sending(double: URControllerDouble) -> None:
    from pcnl_rig.errors import ProtocolError

    names = tuple(f"output_double_register_{i % 48}" for i in range(100))
    client = RTDEClient("127.0.0.1", double.rtde_port, outputs=names, reconnect=False)
    with pytest.raises(ProtocolError, match="the controller accepts at most 2048"):
        client.connect()
