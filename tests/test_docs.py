"""The documentation site: a strict offline build with an API reference for every public name.

The site is built once per session into a temporary folder (``make docs`` builds the same
into ``site/``). Checked: the build succeeds with warnings as errors; every name of
``qbss_pin.__all__`` has its own reference page (read from the site's ``objects.inv``);
every chapter and gallery page is in the navigation; nothing in the site would be fetched
from the network; the API page of the cooperative cell, rendered by headless Chromium
from disk with the network off, shows its docstring; the chapters' equations are typeset by
the vendored KaTeX (read from the DOM Chromium renders, not from the LaTeX source); and the
reference index places every public name under exactly one layer of the package.
"""

from __future__ import annotations

import ast
import html
import os
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from typing import ClassVar

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs_gen"))

from chromium import chromium_executable  # noqa: E402
from hooks import examples, public_names  # noqa: E402
from inventory import read_inventory  # noqa: E402

pytest.importorskip("mkdocs")
pytest.importorskip("mkdocstrings")


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1", DISABLE_MKDOCS_2_WARNING="true")
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"),
         "-d", str(out)],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=600,
    )  # fmt: skip
    warnings = [line for line in run.stderr.splitlines() if "WARNING" in line]
    assert run.returncode == 0, "\n".join(warnings) or run.stderr[-4000:]  # the exit code
    return out


def test_every_public_name_has_its_reference_page(site: Path):
    import qbss_pin

    names = public_names(ROOT / "qbss_pin" / "__init__.py")
    assert names == qbss_pin.__all__  # read statically, the same list the package exports
    items = {i.name: i for i in read_inventory(site / "objects.inv") if i.domain == "py"}
    missing = [n for n in names if f"qbss_pin.{n}" not in items]
    assert not missing, f"no reference entry for {missing}"
    for name in names:
        item = items[f"qbss_pin.{name}"]
        page = item.uri.split("#")[0]
        assert item.priority == 1 and page == f"reference/{name}.html", item
        assert (site / page).is_file()


def test_the_navigation_lists_chapters_gallery_and_reference(site: Path):
    index = (site / "index.html").read_text(encoding="utf-8")
    for chapter in sorted((ROOT / "docs").glob("*.md")):
        assert f'href="{chapter.stem}.html"' in index, chapter.name
    for script in examples():
        assert f'href="gallery/{script.stem}.html"' in index, script.name
        page = (site / "gallery" / f"{script.stem}.html").read_text(encoding="utf-8")
        text = html.unescape(re.sub(r"<[^>]+>", "", page))  # the code as a reader sees it
        assert script.read_text(encoding="utf-8").splitlines()[-1].strip() in text
    assert 'href="reference/CooperativeCell.html"' in index


def test_the_site_fetches_nothing_from_the_network(site: Path):
    import check_offline

    assert check_offline.static_check(site) == []


def test_the_cooperative_cell_page_renders_its_docstring_offline(site: Path, tmp_path: Path):
    import screenshot

    chromium = chromium_executable()
    shot = tmp_path / "cooperative_cell.png"
    status = screenshot.main([
        str(site / "reference" / "CooperativeCell.html"), str(shot), "--chromium", chromium,
        "--expect", "CooperativeCell", "--expect", "rigid object",
    ])  # fmt: skip
    assert status == 0
    if os.environ.get("QBSS_PIN_UPDATE_DOCS") == "1":  # refresh the README's picture
        (ROOT / "docs" / "images" / "api_cooperative_cell.png").write_bytes(shot.read_bytes())


# ---------------------------------------------------------------------------------------------
# typeset equations


class _DisplayMath(HTMLParser):
    """The typeset formulas of a rendered page, as a reader sees them.

    ``displays``: the visible text of each ``.katex-display`` (the HTML rendering only: the
    MathML copy and its LaTeX annotation are left out, so the source text cannot pass for a
    typeset formula); ``inline``: the number of inline ``.katex`` outside displays;
    ``errors``: the number of elements with class ``katex-error``; ``untypeset``: the
    number of ``.arithmatex`` elements with no KaTeX output inside; ``prose``: the visible
    text outside formulas and code, where no LaTeX source may be left.
    """

    VOID: ClassVar[set[str]] = set(
        "area base br col embed hr img input link meta source track wbr".split()
    )

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[tuple[str, set[str]]] = []
        self.displays: list[str] = []
        self.prose = ""
        self.inline = self.errors = self.untypeset = 0
        self._arith: list[list] = []  # [depth, has_katex]

    def _inside(self, cls: str) -> bool:
        return any(cls in classes for _, classes in self.stack)

    def handle_starttag(self, tag, attrs):
        classes = set((dict(attrs).get("class") or "").split())
        if tag in self.VOID:
            return
        if "katex-error" in classes:
            self.errors += 1
        if "arithmatex" in classes:
            self._arith.append([len(self.stack), False])
        if "katex" in classes:
            for entry in self._arith:
                entry[1] = True
            if not self._inside("katex-display"):
                self.inline += 1
        if "katex-display" in classes:
            self.displays.append("")
        self.stack.append((tag, classes))

    def handle_endtag(self, tag):
        if tag in self.VOID or not self.stack:
            return
        self.stack.pop()
        while self._arith and self._arith[-1][0] >= len(self.stack):
            if not self._arith.pop()[1]:
                self.untypeset += 1

    def handle_data(self, data):
        if self._inside("katex-display") and not self._inside("katex-mathml"):
            self.displays[-1] += data
        elif not self._inside("katex") and not any(
            t in {"code", "pre", "script", "style", "head"} for t, _ in self.stack
        ):
            self.prose += data


def _rendered(page: Path, tmp: Path) -> str:
    import screenshot

    run = screenshot.chromium_run(chromium_executable(), page.resolve().as_uri(),
                                  ["--dump-dom"], str(tmp))  # fmt: skip
    assert run.returncode == 0 and "</html>" in run.stdout, run.stderr[-2000:]
    return run.stdout


def _math(dom: str) -> _DisplayMath:
    parser = _DisplayMath()
    parser.feed(dom)
    return parser


LAWS = ["(11)", "(17)", "(18)", "(19)", "(22)", "(36)", "(37)", "(68)", "(69)"]


def test_the_controllers_page_typesets_every_law(site: Path, tmp_path: Path):
    source = (site / "controllers.html").read_text(encoding="utf-8")
    assert 'class="arithmatex"' in source
    assert _math(source).displays == []  # the built HTML holds LaTeX; the browser typesets it
    math = _math(_rendered(site / "controllers.html", tmp_path))
    _check_chapter(math, "controllers")  # parsed, all typeset, no LaTeX left in the prose
    assert math.inline > 30
    for law in LAWS:  # each law is a displayed formula carrying its number as a typeset tag
        shown = [d for d in math.displays if d.rstrip().endswith(law)]
        assert len(shown) == 1, (law, math.displays)
        assert "\\" not in shown[0] and "tag" not in shown[0], shown[0]  # no LaTeX left
    (law_11,) = [d for d in math.displays if d.rstrip().endswith("(11)")]
    assert "K" in law_11 and "σ" in law_11  # K_v, K_p and sigma-hat, as Unicode glyphs


def _check_chapter(math: _DisplayMath, chapter: str) -> None:
    assert math.errors == 0, f"{chapter}: {math.errors} formula(s) KaTeX could not parse"
    assert math.untypeset == 0
    left = re.findall(r".{0,40}(?:\$\$|\\[A-Za-z]+|\$[^$\s][^$]*\$).{0,40}", math.prose)
    assert not left, f"{chapter}: LaTeX source shown as text: {left}"
    assert math.displays and math.inline >= 5, (len(math.displays), math.inline)


@pytest.mark.parametrize("chapter", ["object-space-dynamics", "qbss", "stability", "simulation"])
def test_the_chapters_typeset_their_equations(site: Path, tmp_path: Path, chapter: str):
    _check_chapter(_math(_rendered(site / f"{chapter}.html", tmp_path)), chapter)


def test_the_controllers_page_screenshot_shows_typeset_math(site: Path, tmp_path: Path):
    """The picture a reader sees offline (look at docs/images/docs_controllers_math.png)."""
    import screenshot

    shot = tmp_path / "controllers.png"
    status = screenshot.main([
        str(site / "controllers.html"), str(shot), "--size", "1280,1400",
        "--chromium", chromium_executable(), "--expect", 'class="katex-display"',
    ])  # fmt: skip
    assert status == 0
    if os.environ.get("QBSS_PIN_UPDATE_DOCS") == "1":
        (ROOT / "docs" / "images" / "docs_controllers_math.png").write_bytes(shot.read_bytes())


# ---------------------------------------------------------------------------------------------
# the reference by layer


def _api_settings() -> dict:
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_multi_constructor("!", lambda loader, suffix, node: None)  # !relative etc.
    config = yaml.load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"), Loader=Loader)
    return config["extra"]["api"]


def test_every_public_name_is_placed_in_a_layer():
    import hooks

    import qbss_pin

    hooks.configure(_api_settings())
    placed, unplaced = hooks.layers()
    assert not unplaced, (
        f"public names in no layer of the API reference: {unplaced} (name, defining module). "
        "Define them in a layer's package (qbss_pin/<layer>/) or add them to extra.api.layer_of "
        "in mkdocs.yml"
    )
    names = [n for ns in placed.values() for n in ns]
    assert sorted(names) == sorted(qbss_pin.__all__) and len(names) == len(set(names))
    # the layer is the package folder of the defining module (an independent import)
    import importlib

    for key, ns in placed.items():
        for name in ns:
            obj = getattr(qbss_pin, name)
            module = getattr(obj, "__module__", None) if not isinstance(obj, str) else None
            if module and name not in hooks.LAYER_OF:
                assert module.split(".")[1] == key, (name, module, key)
    assert importlib.import_module("qbss_pin.errors").QbssPinError in {
        getattr(qbss_pin, n) for n in placed["errors"]
    }


def test_a_name_outside_the_layers_is_unplaced():
    import hooks

    hooks.configure(_api_settings())
    assert hooks.layer_of("Anything", "qbss_pin.control.new_law") == "control"
    assert hooks.layer_of("Anything", "qbss_pin.errors") == "errors"
    assert hooks.layer_of("Anything", "qbss_pin.cli.main") is None  # not a layer of the list
    assert hooks.layer_of("Anything", None) is None
    assert hooks.layer_of("__version__", None) == "errors"  # placed by extra.api.layer_of


def test_the_reference_index_lists_every_name_under_exactly_one_layer(site: Path):
    import qbss_pin

    keys = [next(iter(item)) for item in _api_settings()["layers"]]
    assert keys == ["model", "approximation", "control", "plant", "simulation", "studies",
                    "sweeps", "viewer", "errors"]  # fmt: skip
    index = (site / "reference" / "index.html").read_text(encoding="utf-8")
    parts = re.split(r'<h2 id="layer-([a-z_]+)"', index)
    sections = dict(zip(parts[1::2], parts[2::2], strict=True))
    assert list(sections) == keys, list(sections)  # no "layer-none": nothing unplaced
    where: dict[str, list[str]] = {}
    for key, body in sections.items():
        # the first cell of each table row names one public name (a summary may link others)
        for name in re.findall(r'<tr>\s*<td><a href="([A-Za-z_][A-Za-z0-9_]*)\.html"', body):
            where.setdefault(name, []).append(key)
    missing = [n for n in qbss_pin.__all__ if n not in where]
    assert not missing, f"not listed under any layer of the reference index: {missing}"
    twice = {n: ks for n, ks in where.items() if len(ks) != 1}
    assert not twice, f"listed under several layers: {twice}"
    assert set(where) == set(qbss_pin.__all__)
    for key in keys:  # each layer's page: its purpose, and a table of its names
        page = (site / "reference" / key / "index.html").read_text(encoding="utf-8")
        text = html.unescape(re.sub(r"<[^>]+>", "", page))
        purpose = ROOT / "qbss_pin" / key / "__init__.py"
        purpose = purpose if purpose.is_file() else ROOT / "qbss_pin" / f"{key}.py"
        first = ast.get_docstring(ast.parse(purpose.read_text(encoding="utf-8"))).split("\n")[0]
        assert first in text, (key, first)
        for name in (n for n, ks in where.items() if ks == [key]):
            assert f'href="../{name}.html"' in page, (key, name)
