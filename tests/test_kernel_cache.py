"""The compiled kernels' cache: where it is, when it is warm, and what a cold cache prints.

A read-only installation is emulated by running a copy of the package as a user who cannot
write to it (``nobody`` when the tests run as root; else the copy is made read-only): its
kernels must then be cached in the user's cache folder, compiled once and loaded afterwards.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

import qbss_pin
from qbss_pin.cli import main
from qbss_pin.studies import warmup
from qbss_pin.utils import kernel_cache

PACKAGE = Path(qbss_pin.__file__).resolve().parent


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh, empty cache folder for this test (and the module's per-process state)."""
    folder = tmp_path / "numba-cache"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(folder))
    kernel_cache.cache_folder.cache_clear()
    monkeypatch.setattr(kernel_cache, "_announced", False)
    monkeypatch.setattr(warmup, "_warm_in_process", False)
    yield folder
    kernel_cache.cache_folder.cache_clear()


def test_the_fingerprint_follows_the_kernels_sources(tmp_path, monkeypatch):
    copy = tmp_path / "qbss_pin"
    for name in kernel_cache.KERNEL_MODULES:
        (copy / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(PACKAGE / name, copy / name)
    monkeypatch.setattr(kernel_cache, "_PACKAGE", copy)
    kernel_cache.fingerprint.cache_clear()
    try:
        before = kernel_cache.fingerprint()
        kernel = copy / "control" / "kernels.py"
        kernel.write_text(kernel.read_text() + "\n# an edit\n")
        kernel_cache.fingerprint.cache_clear()
        assert kernel_cache.fingerprint() != before
    finally:
        kernel_cache.fingerprint.cache_clear()


def test_warm_is_recorded_beside_the_cache(cache):
    assert kernel_cache.cache_folder() == cache
    assert not kernel_cache.is_warm()
    kernel_cache.mark_warm(12.3)
    assert kernel_cache.is_warm()
    marker = next(cache.glob("qbss_pin-kernels-*.warm"))
    assert kernel_cache.fingerprint() in marker.name


def test_an_unwritable_package_caches_in_the_users_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "user-cache"))
    monkeypatch.setattr(kernel_cache, "_writable", lambda folder: False)
    kernel_cache.cache_folder.cache_clear()
    try:
        assert kernel_cache.cache_folder() == tmp_path / "user-cache" / "numba"
    finally:
        kernel_cache.cache_folder.cache_clear()


def test_a_cold_cache_is_announced_once_per_process(cache, capsys):
    assert kernel_cache.announce_if_cold() and kernel_cache.announce_if_cold()
    err = capsys.readouterr().err
    assert err.count("compiling the numerical kernels once") == 1
    assert str(cache) in err


def test_a_cold_cache_warms_up_once_after_the_input_is_checked(
    cache, monkeypatch, capsys, tmp_path
):
    calls = []

    def fake_warm_up(announce=True):
        kernel_cache.announce_if_cold(show=announce)
        calls.append(announce)

    monkeypatch.setattr(warmup, "warm_up", fake_warm_up)
    # bad input: refused before any compilation
    status = main(["run", "paper", "--set", "gains.k_v=-1", "--out", str(tmp_path / "a")])
    assert status == 2 and calls == []
    argv = ["run", "paper", "--controller", "full", "--set", "simulation.horizon=0.05",
            "--out", str(tmp_path / "b"), "--outputs", "metrics", "--no-progress"]  # fmt: skip
    status = main(argv)
    assert status == 0 and calls == [True]  # once, for the whole process
    assert capsys.readouterr().err.count("compiling the numerical kernels once") == 1


def test_the_warm_up_reaches_every_kernel():
    report = warmup.warm_up(announce=False)
    assert report.missing == () and report.kernels == len(warmup.kernel_dispatchers())
    assert "numerical kernels ready" in report.summary()
    assert kernel_cache.is_warm()


def _read_only_copy(tmp_path: Path) -> Path:
    """A copy of the package whose folders cannot hold a ``__pycache__``.

    As a user without write access (the copy made read-only), or as root, whom permissions do
    not stop: then every ``__pycache__`` is taken by a plain file, so nothing can be written
    there either, as on a read-only file system.
    """
    site = tmp_path / "site"
    shutil.copytree(PACKAGE, site / "qbss_pin", ignore=shutil.ignore_patterns("__pycache__"))
    folders = [site / "qbss_pin", *(p for p in (site / "qbss_pin").rglob("*") if p.is_dir())]
    if os.geteuid() == 0:
        for folder in folders:
            (folder / "__pycache__").write_text("not a folder\n")
    else:
        for path in [site, *site.rglob("*")]:
            mode = path.stat().st_mode
            path.chmod(mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    return site


_PROBE = """
import numpy as np
from qbss_pin.utils import kernel_cache
from qbss_pin.simulation.kernels.stepping import axpy
axpy(2.0, np.ones(3), np.zeros(3))
stats = axpy.stats
print(kernel_cache.cache_folder())
print(sum(stats.cache_misses.values()), sum(stats.cache_hits.values()))
"""


def test_a_read_only_installation_compiles_once_into_the_users_cache(tmp_path):
    site = _read_only_copy(tmp_path)
    user_cache = tmp_path / "user-cache"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(PYTHONPATH=str(site), XDG_CACHE_HOME=str(user_cache), PYTHONDONTWRITEBYTECODE="1")
    outputs = []
    for _ in range(2):
        done = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                              env=env, cwd=tmp_path, timeout=600)  # fmt: skip
        assert done.returncode == 0, done.stderr
        outputs.append(done.stdout.split())
    (folder, compiled, loaded), (_, compiled_again, loaded_again) = outputs
    assert Path(folder) == user_cache / "numba"
    assert (int(compiled), int(loaded)) == (1, 0)  # compiled the first time ...
    assert (int(compiled_again), int(loaded_again)) == (0, 1)  # ... loaded the second
    assert list((user_cache / "numba").rglob("*.nbi"))  # Numba's index files are there
    assert not list(site.rglob("*.nbi"))  # and nothing was written into the installation
