"""Fixtures of the experiment tests: a fast protocol (short depths, quick moves) built from the shipped one."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from experiment_helpers import fast_protocol_dict

from pcnl_rig.experiment.protocol import Protocol, protocol_from_dict


@pytest.fixture
def make_protocol() -> Callable[..., Protocol]:
    """Build a fast protocol; ``edit(data)`` may change the mapping first."""

    def make(edit: Callable[[dict[str, Any]], object] | None = None) -> Protocol:
        data = fast_protocol_dict()
        if edit is not None:
            edit(data)
        return protocol_from_dict(data, "<fast protocol>")

    return make
