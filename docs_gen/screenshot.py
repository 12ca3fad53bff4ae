#!/usr/bin/env python3
"""Screenshot one page of a built site from file:// in headless Chromium, with no network.

Usage: ``screenshot.py PAGE.html OUT.png [--size 1280,1600] [--expect TEXT ...]``

The page is loaded from disk with every http(s) request sent to a dead proxy (127.0.0.1:9), so
the picture shows what a reader sees offline. The PNG is then checked: it must exist, have
the asked size and not be blank (enough distinct grey levels); with ``--expect`` the page's
rendered DOM (``--dump-dom``, same flags) must contain each TEXT, e.g. a docstring sentence,
so a page that rendered but lost its API content fails too. Exit status 0 when all checks
pass, 1 otherwise.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--hide-scrollbars",
    "--proxy-server=http://127.0.0.1:9",
    "--proxy-bypass-list=<-loopback>",  # network off
    "--virtual-time-budget=3000",  # let the theme's JS run before the capture
]


def chromium_run(
    chromium: str, url: str, extra: list[str], tmp: str
) -> subprocess.CompletedProcess[str]:
    """Run headless Chromium on ``url`` with :data:`FLAGS`, a fresh profile and ``extra``."""
    cmd = [chromium, *FLAGS, f"--user-data-dir={tmp}/profile", *extra, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


def png_stats(path: Path) -> tuple[int, int, int]:
    """(width, height, number of distinct grey levels, in steps of 1/64) of a PNG [px]."""
    import numpy as np
    from matplotlib.image import imread

    image = imread(path)
    grey = image[..., :3].mean(axis=-1)
    return image.shape[1], image.shape[0], len(np.unique(np.round(grey * 64)))


def main(argv: list[str] | None = None) -> int:
    """Take the screenshot and check it (see the module docstring); return the exit status."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("page", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--size", default="1280,1600", help="window width,height [px]")
    ap.add_argument(
        "--expect", action="append", default=[], help="text the rendered page must contain"
    )
    ap.add_argument(
        "--chromium", default=shutil.which("chromium") or shutil.which("chromium-browser")
    )
    args = ap.parse_args(argv)
    if not args.page.is_file():
        ap.error(f"{args.page} does not exist")
    if not args.chromium:
        ap.error("no chromium found (install Debian's package chromium, or pass --chromium)")
    url = args.page.resolve().as_uri()
    w, h = (int(v) for v in args.size.split(","))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    ok = True
    with tempfile.TemporaryDirectory(prefix="docs-shot-") as tmp:
        shot = [f"--screenshot={args.out.resolve()}", f"--window-size={w},{h}"]
        run = chromium_run(args.chromium, url, shot, tmp)
        if not args.out.is_file():
            print(f"no screenshot written (exit {run.returncode}):\n{run.stderr[-2000:]}")
            return 1
        if args.expect:
            dom = chromium_run(args.chromium, url, ["--dump-dom"], tmp + "/2").stdout
            for text in args.expect:
                if text not in dom:
                    print(f"rendered page lacks {text!r}")
                    ok = False
    width, height, levels = png_stats(args.out)
    if (width, height) != (w, h):
        print(f"{args.out}: {width}x{height}, expected {w}x{h}")
        ok = False
    if levels < 8:
        print(f"{args.out}: looks blank ({levels} grey levels)")
        ok = False
    print(f"{args.out}: {width}x{height}, {levels} grey levels, {'ok' if ok else 'FAILED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
