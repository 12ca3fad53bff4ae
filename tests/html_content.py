"""What a run.html shows: its drawing commands, decoded, with meshcat's random UUIDs masked.

Meshcat names every geometry and material with a fresh ``uuid4``, so two files of the same
runs differ in bytes; their decoded commands (objects, transforms, the animation's frames)
are equal once those names are masked.
"""

from __future__ import annotations

import base64
import re
from typing import Any

import umsgpack

_BLOB = re.compile(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)")
_UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")


def _mask(value: Any) -> Any:
    if isinstance(value, str):
        return _UUID.sub("<uuid>", value)
    if isinstance(value, dict):
        return {_mask(k): _mask(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_mask(v) for v in value]
    if isinstance(value, umsgpack.Ext):
        return ("ext", value.type, value.data)
    return value


def html_commands(text: str) -> list[Any]:
    """The decoded drawing commands embedded in a run.html, UUIDs masked."""
    return [_mask(umsgpack.unpackb(base64.b64decode(b))) for b in _BLOB.findall(text)]
