"""Arguments of the public calls checked against their annotations, before any work starts.

:func:`checked_arguments` decorates a public function (or a class: its ``__init__``). At
each call it checks every argument against the parameter's annotation, as far as a plain
reading of it goes, and raises :class:`~qbss_pin.errors.ArgumentTypeError` (a ``TypeError``)
that names the call, the parameter, what it takes and what it got. It checks the outer
type (``float``, ``int``, ``bool``, ``str``, ``Path``, ``None``, a sequence, a mapping, a
callable, a class of the package) and the elements of ``Sequence[X]``, ``tuple[X, ...]`` and
``list[X]`` when ``X`` is one of the plain types. Anything it cannot read (``Any``,
``ArrayLike``, a protocol, a name it cannot resolve) is left to the function, whose own
checks say what is wrong with the value.

An instance of a class of the package is checked with ``isinstance``, except that a proxy
(an object whose class defines ``__getattr__``, such as a wrapper that forwards to a cell) is
taken at its word. The annotations are read once, at the first call (the package postpones
annotations, so they are strings until then). A number is any real number but a ``bool``
(``np.float64`` and ``np.int64`` included); an ``int`` parameter takes integers only; a
``float`` one also takes integers.
"""

from __future__ import annotations

import functools
import inspect
import numbers
import os
import sys
import types
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from qbss_pin.errors import ArgumentTypeError, QbssPinError

F = TypeVar("F")

#: Names of annotations left unchecked (anything goes, or the function checks itself).
_UNCHECKED = frozenset({"Any", "object", "Distribution"})
#: Names of array annotations: real numbers, as ``np.asarray(value, dtype=float)`` reads them.
_ARRAYS = frozenset({"ArrayLike", "Array", "NDArray", "np.ndarray", "ndarray", "numpy.ndarray"})
_SEQUENCES = frozenset({"Sequence", "list", "tuple", "Iterable", "Collection"})
_MAPPINGS = frozenset({"Mapping", "dict"})


def checked_arguments(target: F) -> F:
    """Check the arguments of ``target`` (a function, or a class's ``__init__``) at each call.

    Args:
        target: The function or class to decorate.

    Returns:
        The same function (wrapped, same signature and docstring) or class.

    Raises:
        ArgumentTypeError: At call time, an argument of a type its annotation excludes.
    """
    if inspect.isclass(target):
        init = target.__init__
        target.__init__ = _wrap(init, target.__name__, skip_first=True)
        return target
    return _wrap(target, target.__name__)  # type: ignore[arg-type]


def _wrap(function: Callable, label: str, skip_first: bool = False) -> Callable:
    """``function`` with its arguments checked.

    A function is checked before it runs (it may start a long computation). A constructor
    (``skip_first``: its ``self``) runs first, so that a class that validates its own fields
    keeps its messages; the checks then say what its own validation let through or what
    broke it from inside (an ``AttributeError`` on a wrong type, say).
    """
    checks: list[tuple[str, Callable[[Any], str | None], str]] | None = None
    signature = inspect.signature(function)

    def check_all(args: tuple, kwargs: dict) -> None:
        nonlocal checks
        if checks is None:
            checks = _checks(function, signature, skip_first)
        try:
            bound = signature.bind(*args, **kwargs)
        except TypeError as exc:
            raise ArgumentTypeError(f"{label}: {exc}") from None
        for name, check, expected in checks:
            if name in bound.arguments:
                problem = check(bound.arguments[name])
                if problem is not None:
                    raise ArgumentTypeError(f"{label}: {name} must be {expected}; got {problem}")

    if not skip_first:

        @functools.wraps(function)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            check_all(args, kwargs)
            return function(*args, **kwargs)

        return wrapper

    @functools.wraps(function)
    def constructor(*args: Any, **kwargs: Any) -> None:
        try:
            function(*args, **kwargs)
        except QbssPinError:
            raise
        except Exception as exc:
            try:
                check_all(args, kwargs)
            except ArgumentTypeError as wrong:
                raise wrong from exc
            raise
        check_all(args, kwargs)

    return constructor


def _checks(
    function: Callable, signature: inspect.Signature, skip_first: bool
) -> list[tuple[str, Callable[[Any], str | None], str]]:
    # the names of the annotations are those of the module that wrote them: past any wrapper
    namespace = getattr(inspect.unwrap(function), "__globals__", {})
    out = []
    params = list(signature.parameters.values())[1 if skip_first else 0 :]
    for p in params:
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) or p.annotation is p.empty:
            continue
        text = (
            p.annotation if isinstance(p.annotation, str) else getattr(p.annotation, "__name__", "")
        )
        parsed = _parse(str(text), namespace)
        if parsed is not None:
            check, expected = parsed
            out.append((p.name, check, expected))
    return out


def _describe(value: Any) -> str:
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(value).__name__} {text}"


def _split(text: str, separator: str) -> list[str]:
    """``text`` split at ``separator`` outside brackets."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == separator and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    parts.append(text[start:].strip())
    return parts


Check = Callable[[Any], bool]


def _parse(text: str, namespace: dict) -> tuple[Callable[[Any], str | None], str] | None:
    """A check of ``text`` (an annotation) and what it accepts in words; ``None``: unchecked."""
    alternatives = []
    for part in _split(text, "|"):
        one = _alternative(part, namespace)
        if one is None:
            return None  # one alternative we cannot read: leave the whole to the function
        alternatives.append(one)
    words = " or ".join(w for _, w in alternatives)

    def check(value: Any) -> str | None:
        problems = [c(value) for c, _ in alternatives]
        if any(p is None for p in problems):
            return None
        detailed = [p for p in problems if p and not p.startswith(type(value).__name__ + " ")]
        return detailed[0] if detailed else _describe(value)

    return check, words


def _alternative(text: str, namespace: dict) -> tuple[Callable[[Any], str | None], str] | None:
    base, _, inner = text.partition("[")
    base = base.strip().strip("'\"")
    inner = inner[:-1] if inner.endswith("]") else inner
    if base in _UNCHECKED:
        return None
    if base in _ARRAYS:
        return _real_array, "real numbers (an array or a sequence)"
    simple = _simple(base)
    if simple is not None:
        test, words = simple
        return (lambda v: None if test(v) else _describe(v)), words
    if base in _SEQUENCES:
        return _sequence(base, inner, namespace)
    if base in _MAPPINGS:
        return (lambda v: None if isinstance(v, Mapping) else _describe(v)), "a mapping"
    if base == "Callable" or base.endswith("Factory"):
        return (lambda v: None if callable(v) else _describe(v)), "a callable"
    resolved = namespace.get(base)
    if isinstance(resolved, types.GenericAlias):  # an alias such as Pose2 = tuple[float, ...]
        return _parse(str(resolved), namespace)
    if resolved is None:
        return _package_class(base)
    if not inspect.isclass(resolved):
        return None
    if getattr(resolved, "_is_protocol", False):
        return _protocol(resolved)
    return (lambda v: None if _is_instance(v, resolved) else _describe(v)), f"a {base}"


def _is_instance(value: Any, cls: type) -> bool:
    """``isinstance``, or a proxy taken at its word.

    A proxy is an object whose class defines ``__getattr__`` (it delegates): a wrapper that
    forwards to a cell is used as one.
    """
    return isinstance(value, cls) or hasattr(type(value), "__getattr__")


def _real_array(value: Any) -> str | None:
    import numpy as np

    if value is None or isinstance(value, (str, bytes, Mapping)):
        return _describe(value)
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return _describe(value)
    return None


def _protocol(cls: type) -> tuple[Callable[[Any], str | None], str]:
    """Anything with the protocol's methods (``Trajectory``: ``evaluate``)."""
    methods = sorted(n for n, v in vars(cls).items() if callable(v) and not n.startswith("_"))

    def check(value: Any) -> str | None:
        missing = [m for m in methods if not callable(getattr(value, m, None))]
        return f"{_describe(value)} without {', '.join(missing)}" if missing else None

    return check, f"a {cls.__name__} (an object with {', '.join(methods)})"


def _package_class(name: str) -> tuple[Callable[[Any], str | None], str] | None:
    """A check for a public class that a module imports only for type checkers.

    The class is found in the module that defines it, if loaded; if it is not, no instance
    of it exists, and no value is one.
    """
    exports = getattr(sys.modules.get("qbss_pin"), "_EXPORTS", {})
    module = exports.get(name)
    if module is None:
        return None

    def check(value: Any) -> str | None:
        cls = getattr(sys.modules.get(module), name, None)
        if cls is None or not inspect.isclass(cls):
            return _describe(value)
        if getattr(cls, "_is_protocol", False):
            return _protocol(cls)[0](value)
        return None if _is_instance(value, cls) else _describe(value)

    return check, f"a {name}"


def _simple(base: str) -> tuple[Check, str] | None:
    if base == "None":
        return (lambda v: v is None), "None"
    if base == "str":
        return (lambda v: isinstance(v, str)), "a str"
    if base == "Path":
        return (lambda v: isinstance(v, os.PathLike)), "a path"
    if base == "bool":
        return (lambda v: isinstance(v, bool) or _numpy_bool(v)), "True or False"
    if base == "int":
        return (lambda v: isinstance(v, numbers.Integral) and not isinstance(v, bool)), "an integer"
    if base == "float":
        return (lambda v: isinstance(v, numbers.Real) and not isinstance(v, bool)), "a number"
    return None


def _numpy_bool(value: Any) -> bool:
    kind = type(value)
    return kind.__module__ == "numpy" and kind.__name__ in ("bool", "bool_")


def _sequence(
    base: str, inner: str, namespace: dict
) -> tuple[Callable[[Any], str | None], str] | None:
    def outer(v: Any) -> bool:
        if isinstance(v, (str, bytes, Mapping)):
            return False
        if base == "Iterable":
            return hasattr(v, "__iter__")
        if base == "Collection":
            return hasattr(v, "__len__") and hasattr(v, "__iter__")
        return hasattr(v, "__len__") and hasattr(v, "__getitem__")

    items = _split(inner, ",") if inner else []
    if items and items[-1] == "...":
        items = items[:-1]
        fixed = None
    else:
        fixed = len(items) if base == "tuple" and items else None
    element = None
    if len(items) >= 1 and len(set(items)) == 1:
        parsed = _parse(items[0], namespace)
        element = parsed[0] if parsed is not None else None
    words = "a sequence" if base != "tuple" or fixed is None else f"a sequence of {fixed}"
    if base == "Collection":
        words = "a collection (list, tuple, set)"

    def check(v: Any) -> str | None:
        if not outer(v):
            return _describe(v)
        if fixed is not None and len(v) != fixed:
            return f"{len(v)} items"
        if element is not None and base != "Iterable":
            for i, item in enumerate(v):
                problem = element(item)
                if problem is not None:
                    return f"item {i}: {problem}"
        return None

    return check, words
