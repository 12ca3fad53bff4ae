"""Read a Sphinx-style objects.inv (version 2), as written by mkdocstrings."""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass
from pathlib import Path

_LINE = re.compile(
    r"(?x)(?P<name>.+?)\s+(?P<domain>[^\s:]+):(?P<role>\S+)\s+(?P<priority>-?\d+)\s+(?P<uri>\S*)\s+(?P<dispname>.*)"
)


@dataclass(frozen=True)
class Item:
    """One entry of the inventory: a documented name and where its page is."""

    name: str  # e.g. "fakepkg.Motor"
    domain: str  # "py"
    role: str  # "class", "function", "method", "data", ...
    priority: int  # 1 = where it is documented; 2 = an alias (e.g. the defining-module path)
    uri: str  # e.g. "reference/Motor.html#fakepkg.Motor" ("$" expanded)
    dispname: str


def read_inventory(path: Path) -> list[Item]:
    """The entries of a version-2 ``objects.inv`` file (as mkdocstrings writes it)."""
    data = Path(path).read_bytes()
    header, body = [], data
    for _ in range(4):
        line, _, body = body.partition(b"\n")
        header.append(line.decode("utf-8"))
    if header[0] != "# Sphinx inventory version 2" or "zlib" not in header[3]:
        raise ValueError(f"{path}: not a version 2 objects.inv: {header!r}")
    items = []
    for line in zlib.decompress(body).decode("utf-8").splitlines():
        m = _LINE.match(line.rstrip())
        if not m:
            continue
        uri = m["uri"]
        if uri.endswith("$"):
            uri = uri[:-1] + m["name"]
        dispname = m["name"] if m["dispname"] == "-" else m["dispname"]
        items.append(Item(m["name"], m["domain"], m["role"], int(m["priority"]), uri, dispname))
    return items
