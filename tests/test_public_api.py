"""The public API of ``import qbss_pin as qp``: complete, importable, documented, runnable.

- ``__all__`` lists exactly ``__version__`` and the names of the lazy-export table
  ``_EXPORTS``, each importable from the top level and defined in the module the table names;
- the ``if TYPE_CHECKING:`` imports of ``qbss_pin/__init__.py`` (what type checkers and the API
  reference read) import exactly those names from exactly those modules;
- every public name has a docstring with an ``Example`` section whose doctest passes (one
  test per name; the examples run in about a second each, files in temporary folders);
- ``import qbss_pin`` stays quick (no Pinocchio, Numba, Matplotlib, Meshcat or SciPy), and the
  README's first snippet runs from a folder outside the repository.
"""

from __future__ import annotations

import ast
import doctest
import importlib
import inspect
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

import qbss_pin as qp
from qbss_pin import _EXPORTS

INIT = Path(qp.__file__)

#: Names whose examples are still to be written (the model layer and the live viewer, being
#: changed elsewhere); strict, so that a mark goes as soon as its example arrives.
EXAMPLE_PENDING: frozenset[str] = frozenset()

#: Libraries a bare ``import qbss_pin`` must not load (each takes a noticeable time).
HEAVY_MODULES = ("pinocchio", "numba", "matplotlib", "meshcat", "scipy")

#: A line that opens a Google-style example section.
EXAMPLE_SECTION = re.compile(r"^\s*Examples?:\s*$", re.MULTILINE)

PUBLIC = sorted(_EXPORTS)


def _cases(names: list[str]) -> list:
    """``names`` as parameters, the pending ones marked as expected failures."""
    pending = pytest.mark.xfail(strict=True, reason="example pending")
    return [pytest.param(n, marks=pending) if n in EXAMPLE_PENDING else n for n in names]


def _fresh_environment() -> dict[str, str]:
    """This process's environment without a ``PYTHONPATH`` that could point at the checkout."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env["MPLBACKEND"] = "Agg"
    return env


# ---------------------------------------------------------------------- (a) __all__
def test_all_lists_every_export_once() -> None:
    assert len(qp.__all__) == len(set(qp.__all__)), "a name appears twice in __all__"
    assert set(qp.__all__) == {"__version__", *_EXPORTS}
    assert EXAMPLE_PENDING <= set(_EXPORTS), "a pending name is no longer public"


def test_every_public_name_is_importable_from_its_module() -> None:
    namespace: dict[str, object] = {}
    exec("from qbss_pin import *", namespace)  # what __all__ promises
    assert set(qp.__all__) <= set(namespace)
    wrong = {}
    for name, module in _EXPORTS.items():
        value = getattr(qp, name)
        assert value is getattr(importlib.import_module(module), name)
        assert value is namespace[name]
        defined_in = getattr(value, "__module__", module)
        if defined_in != module:
            wrong[name] = (module, defined_in)
    assert not wrong, f"_EXPORTS names another module than the defining one: {wrong}"
    assert isinstance(qp.__version__, str) and qp.__version__
    assert set(qp.__all__) <= set(dir(qp))


# ---------------------------------------------------------------------- (b) TYPE_CHECKING
def _type_checking_imports() -> dict[str, set[str]]:
    """``{module: names}`` imported under ``if TYPE_CHECKING:`` in ``qbss_pin/__init__.py``."""
    tree = ast.parse(INIT.read_text(encoding="utf-8"))
    blocks = [
        node
        for node in tree.body
        if isinstance(node, ast.If)
        and isinstance(node.test, ast.Name)
        and node.test.id == "TYPE_CHECKING"
    ]
    assert len(blocks) == 1, "qbss_pin/__init__.py needs one top-level `if TYPE_CHECKING:`"
    imports: dict[str, set[str]] = {}
    for node in blocks[0].body:
        assert isinstance(node, ast.ImportFrom) and node.level == 0, ast.dump(node)
        for alias in node.names:
            assert alias.asname is None, f"{alias.name} is imported under another name"
            names = imports.setdefault(node.module or "", set())
            assert alias.name not in names, f"{alias.name} imported twice from {node.module}"
            names.add(alias.name)
    return imports


def test_type_checking_imports_match_the_export_table() -> None:
    imports = _type_checking_imports()
    expected: dict[str, set[str]] = {}
    for name, module in _EXPORTS.items():
        expected.setdefault(module, set()).add(name)
    assert imports == expected
    every = [n for names in imports.values() for n in names]
    assert len(every) == len(set(every)), "a name is imported from two modules"


# ---------------------------------------------------------------------- (c) docstrings
@pytest.mark.parametrize("name", _cases(PUBLIC))
def test_public_name_has_a_docstring_with_an_example(name: str) -> None:
    doc = getattr(qp, name).__doc__  # its own docstring, not an inherited one
    assert doc and doc.strip(), f"{name} has no docstring"
    assert EXAMPLE_SECTION.search(doc), f"the docstring of {name} has no Example section"


# ---------------------------------------------------------------------- (d) doctests
@pytest.mark.parametrize("name", _cases(PUBLIC))
def test_public_name_example_runs(
    name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from qbss_pin.studies.builders import unregister_controller

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # the examples' mkdtemp() folders
    registered = set(qp.controller_names())
    obj = getattr(qp, name)
    finder = doctest.DocTestFinder(recurse=False)  # the object's own docstring only
    tests = [t for t in finder.find(obj, name, module=inspect.getmodule(obj), globs={})]
    assert sum(len(t.examples) for t in tests) > 0, f"the docstring of {name} has no example"
    runner = doctest.DocTestRunner(
        optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False
    )
    report: list[str] = []
    try:
        for test in tests:
            runner.run(test, out=report.append)
    finally:
        for added in set(qp.controller_names()) - registered:
            unregister_controller(added)  # an example's registration stays in its example
    assert runner.failures == 0, "".join(report)


# ---------------------------------------------------------------------- (e) a fresh process
def test_import_loads_no_heavy_library() -> None:
    code = (
        "import sys, qbss_pin as qp\n"
        f"heavy = [m for m in {HEAVY_MODULES!r} if m in sys.modules]\n"
        "print('heavy:', ','.join(heavy) or '-')\n"
        "print('names:', len(qp.__all__), len(dir(qp)) >= len(qp.__all__))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env=_fresh_environment(),
    )
    assert done.returncode == 0, done.stderr
    assert "heavy: -\n" in done.stdout, f"import qbss_pin loads {done.stdout}"
    assert f"names: {len(qp.__all__)} True" in done.stdout


def test_readme_snippet_runs_outside_the_repository(tmp_path: Path) -> None:
    code = (
        "import qbss_pin as qp; s = qp.load_scenario('paper'); "
        "r = qp.simulate_scenario(s, 'observer', horizon=1.0); "
        "print(r.completed, len(r), float(r.t[-1]), qp.__file__)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env=_fresh_environment(),
    )
    assert done.returncode == 0, done.stderr
    completed, samples, t_final, location = done.stdout.split()
    assert (completed, samples, t_final) == ("True", "201", "1.0")  # 200 Hz recording
    assert not Path(location).is_relative_to(tmp_path)  # the installed package, not a copy
    assert list(tmp_path.iterdir()) == [], "the snippet wrote into the working folder"
