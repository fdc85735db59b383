"""MCAP metadata records hold ``dict[str, str]`` only: encode other values as JSON and decode them back exactly.

String values are stored as they are (so Foxglove shows them plainly); the names of the JSON-encoded keys are kept in
one reserved key, so decoding never has to guess whether ``"42"`` was a string or a number.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

from pcnl_rig.errors import RigError

#: Reserved key listing the keys whose values are JSON.
JSON_KEYS = "_json_keys"


def encode_metadata(values: Mapping[str, object]) -> dict[str, str]:
    """Metadata record content for ``values``.

    :raises RigError: a value cannot be encoded as JSON, or a key collides with the reserved key.
    """
    out: dict[str, str] = {}
    json_keys: list[str] = []
    for key, value in values.items():
        if key == JSON_KEYS:
            raise RigError(f"metadata key {JSON_KEYS!r} is reserved")
        if isinstance(value, str):
            out[str(key)] = value
            continue
        try:
            out[str(key)] = json.dumps(value, ensure_ascii=False, separators=(",", ":"))
        except (TypeError, ValueError) as err:
            raise RigError(f"metadata value for {key!r} cannot be recorded as JSON: {err}") from err
        json_keys.append(str(key))
    if json_keys:
        out[JSON_KEYS] = json.dumps(json_keys)
    return out


def decode_metadata(record: Mapping[str, str]) -> dict[str, object]:
    """Inverse of :func:`encode_metadata`; a record written by another tool (no reserved key) comes back as strings."""
    json_keys: set[str] = set()
    if JSON_KEYS in record:
        try:
            json_keys = set(json.loads(record[JSON_KEYS]))
        except (ValueError, TypeError):
            json_keys = set()
    out: dict[str, object] = {}
    for key, value in record.items():
        if key == JSON_KEYS:
            continue
        if key in json_keys:
            try:
                out[key] = json.loads(value)
                continue
            except ValueError:
                pass  # damaged value: keep the raw text rather than lose it
        out[key] = value
    return out
