"""Whether an object still uses a base class's own methods (no subclass override).

The compiled fast paths reproduce what a shipped class's methods compute; a subclass that
overrides one of those methods changes the computation, so the fast path must step aside.
"""

from __future__ import annotations


def uses_definitions_of(obj: object, owner: type, names: tuple[str, ...]) -> bool:
    """True when ``type(obj)`` uses ``owner``'s own ``names`` (no subclass overrides them)."""
    cls = type(obj)
    return isinstance(obj, owner) and all(getattr(cls, n) is getattr(owner, n) for n in names)
