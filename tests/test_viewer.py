"""The Meshcat viewer: self-contained HTML animation, live server lifecycle, browser rendering."""

from __future__ import annotations

import base64
import os
import re
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("meshcat")
pytest.importorskip("pinocchio")

from chromium import chromium_executable

from qbss_pin.studies.scenario import load_scenario, with_horizon
from qbss_pin.studies.study import run_controller
from qbss_pin.viewer.cell_viewer import open_viewer
from qbss_pin.viewer.html import write_html
from qbss_pin.viewer.scene import expected_frame_count

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "test-artifacts"
FPS = 30
BLOB = re.compile(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)")


def _run(horizon: float, controller: str):
    return run_controller(with_horizon(load_scenario("paper"), horizon), controller, progress=False)


@pytest.fixture(scope="module")
def short_results():
    return {c: _run(1.0, c) for c in ("observer", "full")}


@pytest.fixture(scope="module")
def long_html(tmp_path_factory):
    """A 20 s observer run as HTML (about 4 s to simulate)."""
    path = tmp_path_factory.mktemp("viewer") / "run20.html"
    write_html({"observer": _run(20.0, "observer")}, path, fps=FPS, forces="grasp")
    return path


def _commands(text: str) -> list[dict]:
    import umsgpack

    return [umsgpack.unpackb(base64.b64decode(b)) for b in BLOB.findall(text)]


def _external_urls(text: str) -> list[str]:
    urls = re.findall(r"https?://[^\s\"'<>()\\]+", text)
    return [u for u in urls if not u.startswith(("http://www.w3.org/", "https://www.w3.org/"))]


def test_html_is_self_contained_with_expected_frames(short_results, tmp_path):
    path = write_html(short_results, tmp_path / "run.html", fps=FPS)
    text = path.read_text()
    assert "MeshCat.Viewer" in text and len(text) > 500_000  # main.min.js is inline
    assert "<script src" not in text
    # no network: the only URLs are XML namespaces (identifiers, never fetched)
    assert _external_urls(text) == []
    assert not re.findall(r"(?:src|href)\s*=\s*[\"']?https?://", text)
    cmds = _commands(text)
    anims = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anims) == 1
    n = expected_frame_count(1.0, FPS)
    assert n == 31
    tracks = {
        a["path"]: {t["name"]: len(t["keys"]) for t in a["clip"]["tracks"]}
        for a in anims[0]["animations"]
    }
    for run in ("observer", "full"):
        for body in ("arm1", "arm2", "object"):
            nodes = [p for p in tracks if f"/qbss_pin/{run}/{body}/visuals/" in p]
            assert nodes, (run, body)
            for p in nodes:
                assert tracks[p][".position"] == n and tracks[p][".quaternion"] == n
        assert any(f"/qbss_pin/{run}/trail/" in p for p in tracks)  # progressive trail
    assert all(a["clip"]["fps"] == FPS for a in anims[0]["animations"])
    assert "observer" in text[: text.index("<script>")]  # legend in the title / overlay


def test_html_size_20s_run(long_html):
    size = long_html.stat().st_size
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "viewer_sizes.txt").write_text(f"20 s observer run with forces: {size} B\n")
    assert size < 5_000_000
    n = expected_frame_count(20.0, FPS)
    anims = [c for c in _commands(long_html.read_text()) if c["type"] == "set_animation"]
    keys = [len(t["keys"]) for a in anims[0]["animations"] for t in a["clip"]["tracks"]]
    assert max(keys) == n == 601


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_live_server_serves_and_closes(short_results):
    viewer = open_viewer()
    proc = viewer.server_process
    try:
        url = viewer.url
        m = re.match(r"http://127\.0\.0\.1:(\d+)/static/", url)
        assert m, url
        port = int(m.group(1))
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200
            page = r.read().decode()
        assert "<html" in page.lower() and "main.min.js" in page
        viewer.play(short_results, speed=20.0)  # 1 s at 20x: 50 ms
        assert set(viewer.runs) == {"observer", "full"}
        html = viewer.show_inline()
        assert url in html.data
    finally:
        viewer.close()
    assert proc.poll() is not None  # the subprocess exited
    deadline = time.monotonic() + 5
    while _port_open(port) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _port_open(port)
    viewer.close()  # idempotent


def _screenshot(exe: str, url: str, out: Path) -> np.ndarray:
    from matplotlib.image import imread

    with tempfile.TemporaryDirectory() as profile:
        subprocess.run(
            [
                exe,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                f"--user-data-dir={profile}",
                "--hide-scrollbars",
                "--window-size=1024,768",
                "--virtual-time-budget=4000",
                f"--screenshot={out}",
                url,
            ],
            check=True,
            timeout=90,
            capture_output=True,
        )
    return imread(out)[:, :, :3]


def test_browser_renders_and_animates(long_html):
    exe = chromium_executable()
    ARTIFACTS.mkdir(exist_ok=True)
    base = long_html.resolve().as_uri()
    a = _screenshot(exe, base + "#t=1", ARTIFACTS / "meshcat_t1.png")
    b = _screenshot(exe, base + "#t=12", ARTIFACTS / "meshcat_t12.png")
    assert a.shape == (768, 1024, 3)
    # robot drawn: coloured (non-grey) pixels in the central region; the background is
    # white and the grid grey, the runs are coloured
    centre = a[150:650, 150:900]
    saturation = centre.max(axis=2) - centre.min(axis=2)
    assert (saturation > 0.3).mean() > 0.02
    # the animation plays: the two moments differ
    changed = np.abs(a - b).max(axis=2) > 0.1
    assert changed.mean() > 0.005
    if os.environ.get("QBSS_PIN_UPDATE_DOCS") == "1":  # refresh the README's screenshot
        docs = ROOT / "docs" / "images"
        docs.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ARTIFACTS / "meshcat_t12.png", docs / "meshcat_playback.png")


@pytest.mark.parametrize("host", [None, "0.0.0.0"])
def test_browser_renders_the_live_viewer_through_its_printed_url(short_results, capsys, host):
    exe = chromium_executable()
    ARTIFACTS.mkdir(exist_ok=True)
    viewer = open_viewer(host=host)
    try:
        printed = capsys.readouterr()
        url = printed.out.strip().splitlines()[-1]  # meshcat prints the URL last
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/static/", url), printed.out
        assert url == viewer.url
        assert (host is not None) == ("reachable from the network" in printed.err)
        for name, result in short_results.items():
            viewer.add_run(name, result)
        viewer.show("observer", 0.5)
        shot = _screenshot(exe, url, ARTIFACTS / f"meshcat_live_{host or 'loopback'}.png")
    finally:
        viewer.close()
    assert shot.shape == (768, 1024, 3)
    centre = shot[150:650, 150:900]
    saturation = centre.max(axis=2) - centre.min(axis=2)
    assert (saturation > 0.3).mean() > 0.02  # the runs drawn, fed by the websocket
