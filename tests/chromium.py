"""Headless Chromium for the tests that render pages (the viewer's HTML, the docs site).

Debian's package ``chromium`` (``/usr/bin/chromium``): installed with apt-get when the tests
run as root on a machine that has it and it is missing, else the test is skipped.
"""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest


def chromium_executable() -> str:
    """The Chromium executable, installing Debian's package if needed (or skip the test)."""
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe:
        return exe
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        pytest.skip("chromium is not installed and cannot be installed (not root / no apt-get)")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    try:
        subprocess.run(["apt-get", "update"], check=True, timeout=300, env=env, capture_output=True)
        subprocess.run(
            ["apt-get", "install", "-y", "chromium"],
            check=True,
            timeout=600,
            env=env,
            capture_output=True,
        )
    except (subprocess.SubprocessError, OSError) as exc:
        pytest.skip(f"chromium could not be installed: {exc}")
    exe = shutil.which("chromium")
    if not exe:
        pytest.skip("apt-get install chromium did not provide a chromium executable")
    return exe
