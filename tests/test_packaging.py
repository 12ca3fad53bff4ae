"""The wheel ships the URDFs: a non-editable install, outside the repository, loads the cell."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed_wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Build the wheel from a copy of the sources and install it into an empty folder."""
    root = tmp_path_factory.mktemp("wheel")
    src = root / "src"
    for name in ("pyproject.toml", "README.md", "qbss_pin", "urdf"):
        source = REPO / name
        if source.is_dir():
            shutil.copytree(source, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            src.mkdir(exist_ok=True)
            shutil.copy2(source, src / name)
    dist = root / "dist"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(dist),
            str(src),
        ],
        check=True,
    )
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


@pytest.mark.parametrize("folder", ["model/cells", "studies/scenarios", "sweeps/specs"])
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
