"""`pcnl-rig sim serve --only ft300` as a process: its first line says where it serves; the driver finds it."""

from __future__ import annotations

import json
import subprocess
import sys

from pcnl_rig.drivers.ft300 import FT300


def test_sim_serve_ft300_process() -> None:
    proc = subprocess.Popen([sys.executable, "-m", "pcnl_rig.cli", "sim", "serve", "--only", "ft300"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()  # blocks until the process has started its doubles (or died)
        assert first, f"sim serve printed nothing: {proc.stderr.read() if proc.stderr else ''}"
        where = json.loads(first)["ft300"]
        with FT300.serial(where["port"]) as ft:
            assert ft.identity.firmware.startswith("F")
        with FT300.urcap(where["urcap_host"], stream_port=where["urcap_stream_port"],
                         command_port=where["urcap_command_port"]) as ft:
            assert ft.identity.serial_number == "FTS-0042"
    finally:
        proc.terminate()
        proc.wait(timeout=10)
