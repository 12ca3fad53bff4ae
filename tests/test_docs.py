"""The documentation site: a strict offline build with an API reference for every public name.

The site is built once per session into a temporary folder (``make docs`` builds the same
into ``site/``). Checked: the build succeeds with warnings as errors; every name of
``qbss_pin.__all__`` has its own reference page (read from the site's ``objects.inv``);
every chapter and gallery page is in the navigation; nothing in the site would be fetched
from the network; and the API page of the cooperative cell, rendered by headless Chromium
from disk with the network off, shows its docstring.
"""

from __future__ import annotations

import html
import os
import re
import subprocess
import sys
from pathlib import Path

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
