"""The wheel ships the URDFs: a non-editable install, outside the repository, loads the cell.

The distributions are built as a release would be, ``python -m build`` (sdist, then the wheel
from the sdist), from a copy of the sources; both carry the licence (LICENSE, the
BSD-3-Clause text that pyproject.toml declares), and CITATION.cff is valid CFF 1.2.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]


SOURCES = ("pyproject.toml", "README.md", "LICENSE", "CITATION.cff", "MANIFEST.in", "qbss_pin",
           "urdf")  # fmt: skip


@pytest.fixture(scope="module")
def dist(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``python -m build`` on a copy of the sources: the folder with the sdist and the wheel."""
    root = tmp_path_factory.mktemp("dist")
    src = root / "src"
    src.mkdir()
    for name in SOURCES:
        source = REPO / name
        if source.is_dir():
            shutil.copytree(source, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(source, src / name)
    out = root / "dist"
    subprocess.run(
        [sys.executable, "-m", "build", "--no-isolation", "--outdir", str(out), str(src)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    return out


@pytest.fixture(scope="module")
def installed_wheel(dist: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel of :func:`dist` installed into an empty folder."""
    root = tmp_path_factory.mktemp("wheel")
    wheels = list(dist.glob("qbss_pin-*.whl"))
    assert len(wheels) == 1, wheels
    site = root / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--target",
            str(site),
            str(wheels[0]),
        ],
        check=True,
    )
    return site


def test_wheel_marks_the_package_typed(installed_wheel: Path) -> None:
    assert (installed_wheel / "qbss_pin" / "py.typed").is_file()  # PEP 561: hints are used


def test_wheel_contains_urdfs(installed_wheel: Path) -> None:
    shipped = sorted(
        p.name for p in (installed_wheel / "qbss_pin" / "model" / "urdf").glob("*.urdf")
    )
    assert shipped == sorted(p.name for p in (REPO / "urdf").glob("*.urdf"))


@pytest.mark.parametrize(
    "folder", ["model/cells", "model/spatial_cells", "studies/scenarios", "sweeps/specs"]
)
def test_wheel_contains_the_shipped_toml_files(installed_wheel: Path, folder: str) -> None:
    shipped = sorted(p.name for p in (installed_wheel / "qbss_pin" / folder).glob("*.toml"))
    assert shipped == sorted(p.name for p in (REPO / "qbss_pin" / folder).glob("*.toml"))
    assert shipped  # the folder is not empty in the repository either


def test_installed_package_loads_default_cell_outside_repo(
    installed_wheel: Path, tmp_path: Path
) -> None:
    code = (
        "import qbss_pin, numpy as np\n"
        "from qbss_pin.model.resources import urdf_directory\n"
        "print(qbss_pin.__file__)\n"
        "print(urdf_directory())\n"
        "cell = qbss_pin.CooperativeCell.default()\n"
        "x = np.array([0.0, 1.65, 0.0])\n"
        "print(cell.closure_residual(cell.ik(x), x))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(installed_wheel)}
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.splitlines()
    assert Path(out[0]).resolve().is_relative_to(installed_wheel.resolve())
    assert Path(out[1]).resolve().is_relative_to(installed_wheel.resolve())
    assert float(out[2]) < 1e-10


def test_wheel_metadata_carries_the_licence(dist: Path) -> None:
    import email
    import zipfile

    (wheel,) = dist.glob("qbss_pin-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        (meta,) = [n for n in names if n.endswith(".dist-info/METADATA")]
        info = email.message_from_bytes(z.read(meta))
        licences = [n for n in names if ".dist-info/licenses/" in n]
        assert [n.rsplit("/", 1)[-1] for n in licences] == ["LICENSE"], names
        shipped = z.read(licences[0]).decode()
    assert shipped == (REPO / "LICENSE").read_text(encoding="utf-8")
    assert info["License-Expression"] == "BSD-3-Clause"
    assert info.get_all("License-File") == ["LICENSE"]


def test_sdist_carries_the_licence_and_the_citation(dist: Path) -> None:
    import tarfile

    (sdist,) = dist.glob("qbss_pin-*.tar.gz")
    with tarfile.open(sdist) as tar:
        members = {m.name.split("/", 1)[1]: m for m in tar.getmembers() if "/" in m.name}
        assert "LICENSE" in members and "CITATION.cff" in members, sorted(members)
        text = tar.extractfile(members["LICENSE"]).read().decode()
    assert text == (REPO / "LICENSE").read_text(encoding="utf-8")


def test_the_licence_is_the_one_pyproject_declares() -> None:
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert project["license"] == "BSD-3-Clause"
    text = (REPO / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("BSD 3-Clause License")
    holder = project["authors"][0]["name"]
    assert re.search(rf"^Copyright \(c\) \d{{4}}, {re.escape(holder)}$", text, re.M), holder
    # the three clauses and the disclaimer of the SPDX text
    clauses = (
        "Redistributions of source code must retain",
        "Redistributions in binary form must reproduce",
        "Neither the name of the copyright holder nor the names of its",
        'THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS "AS IS"',
    )
    for clause in clauses:
        assert clause in text, clause


def test_citation_file_is_cff_1_2() -> None:
    import datetime

    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((REPO / "CITATION.cff").read_text(encoding="utf-8"))
    # the keys CFF 1.2.0 requires, with their types
    assert cff["cff-version"] == "1.2.0"
    assert isinstance(cff["message"], str) and cff["message"].strip()
    assert isinstance(cff["title"], str) and cff["title"].startswith("qbss_pin")
    assert cff["authors"] and all("name" in a or "family-names" in a for a in cff["authors"])
    assert cff.get("type", "software") in {"software", "dataset"}
    # the same facts as the package metadata
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert cff["version"] == project["version"]
    assert cff["license"] == project["license"]
    assert "date-released" not in cff or isinstance(cff["date-released"], datetime.date)
    # the paper, as a reference: a CFF reference needs type, title and authors
    (paper,) = [r for r in cff["references"] if r["type"] == "article"]
    assert "Bernstein-Schurer-Stancu" in paper["title"]
    assert [a["family-names"] for a in paper["authors"]] == [
        "Izadbakhsh", "Deylami", "Khorashadizadeh",
    ]  # fmt: skip
    allowed = {"type", "title", "authors", "journal", "year", "volume", "issue", "start",
               "end", "doi", "url", "keywords", "abstract", "notes", "date-published"}  # fmt: skip
    assert set(paper) <= allowed, set(paper) - allowed
