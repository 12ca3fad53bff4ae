"""The package's layers, read from its imports: no module imports a layer above its own.

The layers, from the floor up (each may import the layers below it and its own):

==============  ==========================================================================
foundation      ``qbss_pin.errors``, ``qbss_pin._version``, ``qbss_pin.utils``
approximation   q-calculus, the q-BSS basis, the other approximators, the regressor
model           arms, object, motors, the cooperative cell, its URDF and cell files
plant           the electrically driven cell: motors' circuits, disturbance, sensors
control         the controller interface, the paper's controllers, gains, trajectories
simulation      the engine (continuous and sampled), its kernels, the result
viewer          Meshcat, live and as one HTML file
studies         scenarios, the paper study, metrics, figures, report, stability, comparison
sweeps          sweep files, runners (local, Dask), the table, the summary
cli             the ``qbss-pin`` command
api             ``qbss_pin/__init__.py``: the public workflow API
==============  ==========================================================================
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "qbss_pin"

LAYERS = (
    "foundation",
    "approximation",
    "model",
    "plant",
    "control",
    "simulation",
    "viewer",
    "studies",
    "sweeps",
    "cli",
    "api",
)
#: Modules and folders of the package that are not a subpackage named for its layer.
_FOUNDATION = {"qbss_pin.errors", "qbss_pin._version", "qbss_pin.utils"}
_API = {"qbss_pin", "qbss_pin.__main__"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _layer(module: str) -> str:
    """The layer of a module of the package (``qbss_pin.model.cooperative_cell`` -> model)."""
    if module in _API:
        return "api"
    for prefix in _FOUNDATION:
        if module == prefix or module.startswith(prefix + "."):
            return "foundation"
    parts = module.split(".")
    if len(parts) >= 2 and parts[1] in LAYERS:
        return parts[1]
    raise AssertionError(f"module {module} belongs to no layer: place it in one of {LAYERS}")


def _imports(path: Path, source: str | None = None) -> list[tuple[int, str]]:
    """``(line, module)`` of every import of the package in ``path`` (at any depth).

    ``source`` replaces the file's text (to check the checker on planted imports).
    """
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: list[tuple[int, str]] = []
    text = path.read_text() if source is None else source
    for node in ast.walk(ast.parse(text, str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith("qbss_pin")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("qbss_pin"):
                continue
            if target == "qbss_pin":  # from qbss_pin import a_module or a public name
                for alias in node.names:
                    sub = f"qbss_pin.{alias.name}"
                    is_module = (PACKAGE / alias.name).is_dir() or (
                        PACKAGE / f"{alias.name}.py"
                    ).is_file()
                    found.append((node.lineno, sub if is_module else "qbss_pin"))
            else:
                found.append((node.lineno, target))
    return found


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def test_every_module_is_in_a_layer():
    layers = {_module_name(p): _layer(_module_name(p)) for p in MODULES}
    assert set(layers.values()) == set(LAYERS)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_no_module_imports_a_layer_above_its_own(path: Path):
    above = _violations(path)
    layer = _layer(_module_name(path))
    assert not above, f"{_module_name(path)} ({layer}) imports a layer above it: {above}"


def _violations(path: Path, source: str | None = None) -> list[str]:
    own = LAYERS.index(_layer(_module_name(path)))
    return [
        f"line {line}: {target} ({_layer(target)})"
        for line, target in _imports(path, source)
        if LAYERS.index(_layer(target)) > own
    ]


def test_the_rule_is_not_vacuous():
    # the checker sees imports at any depth, relative or absolute, and catches planted ones
    cell = PACKAGE / "model" / "cooperative_cell.py"
    assert any(target == "qbss_pin.model.kernels" for _, target in _imports(cell))
    planted = (
        "def f():\n"
        "    from ..viewer.cell_viewer import CellViewer\n"
        "    import qbss_pin.studies.study\n"
        "    from qbss_pin import sweeps\n"
        "from . import kernels\n"
    )
    found = _violations(cell, planted)
    assert [v.split(": ")[1].split(" ")[0] for v in found] == [
        "qbss_pin.viewer.cell_viewer",
        "qbss_pin.studies.study",
        "qbss_pin.sweeps",
    ]
    with pytest.raises(AssertionError, match="belongs to no layer"):
        _layer("qbss_pin.somewhere_new")


@pytest.mark.parametrize("layer", [layer for layer in LAYERS if layer not in ("foundation", "api")])
def test_each_layer_says_what_it_is_and_what_it_may_import(layer: str):
    doc = ast.get_docstring(ast.parse((PACKAGE / layer / "__init__.py").read_text()))
    assert doc, f"qbss_pin/{layer}/__init__.py has no docstring"
    match = re.search(r"^May import: (.+?)(?:\n\n|\Z)", doc, re.M | re.S)
    assert match, f"qbss_pin/{layer}/__init__.py: no 'May import: ...' paragraph"
    declared = [name.strip(" .\n") for name in match.group(1).split(",")]
    assert declared == list(LAYERS[: LAYERS.index(layer)]), (
        f"qbss_pin/{layer}/__init__.py declares {declared}; the layers below it are "
        f"{list(LAYERS[: LAYERS.index(layer)])}"
    )


def test_every_compiled_kernel_lives_in_its_layers_kernel_module():
    # "each layer's compiled kernels in one place": Numba's decorators appear only there
    from qbss_pin.utils.kernel_cache import KERNEL_MODULES

    allowed = {PACKAGE / name for name in KERNEL_MODULES}
    compiled = set()
    for path in MODULES:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for decorator in node.decorator_list:
                    target = decorator.func if isinstance(decorator, ast.Call) else decorator
                    name = getattr(target, "id", getattr(target, "attr", ""))
                    if name in ("njit", "jit", "vectorize", "guvectorize", "cfunc"):
                        compiled.add(path)
    assert compiled, "the checker found no kernel at all"
    assert compiled <= allowed, f"compiled code outside the kernel modules: {compiled - allowed}"
    assert allowed <= compiled, f"kernel modules without a kernel: {allowed - compiled}"
