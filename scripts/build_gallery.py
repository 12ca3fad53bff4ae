"""Run every example and keep what the documentation's gallery shows: its figure and output.

Each ``examples/NAME.py`` runs in a fresh interpreter with ``out/gallery/NAME`` as its output
folder; its printed text goes to ``docs/images/gallery/NAME.txt`` and its figure (``NAME.png``,
else a study's Fig. 1, else the newest PNG it wrote) to ``docs/images/gallery/NAME.png``,
with the wall time it took printed here. Rerun after changing an example; ``make docs``
builds from what is there.

Run: ``python scripts/build_gallery.py [NAME ...]``
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GALLERY = ROOT / "docs" / "images" / "gallery"


def _figure(out: Path, stem: str) -> Path | None:
    """The example's figure: ``STEM.png``, else a study's Fig. 1, else its newest PNG."""
    figures = sorted(out.rglob("*.png"), key=lambda p: p.stat().st_mtime) if out.exists() else []
    for wanted in (f"{stem}.png", "fig1_xy_path.png", "distributions.png"):
        named = [p for p in figures if p.name == wanted]
        if named:
            return named[0]
    return figures[-1] if figures else None


def main(names: list[str]) -> int:
    """Run the examples named (default: all); return the number that failed."""
    GALLERY.mkdir(parents=True, exist_ok=True)
    scripts = sorted((ROOT / "examples").glob("*.py"))
    failed = 0
    for script in scripts:
        if names and script.stem not in names:
            continue
        out = ROOT / "out" / "gallery" / script.stem
        shutil.rmtree(out, ignore_errors=True)
        start = time.perf_counter()
        done = subprocess.run(
            [sys.executable, str(script), str(out)],
            cwd=ROOT,
            env={**os.environ, "MPLBACKEND": "Agg"},
            capture_output=True,
            text=True,
            stdin=subprocess.DEVNULL,
        )
        wall = time.perf_counter() - start
        if done.returncode:
            failed += 1
            print(f"{script.name}: FAILED after {wall:.1f} s\n{done.stderr}")
            continue
        text = done.stdout.replace(str(out), f"out/examples/{script.stem}")
        (GALLERY / f"{script.stem}.txt").write_text(text)
        figure = _figure(out, script.stem)
        if figure is not None:
            shutil.copy2(figure, GALLERY / f"{script.stem}.png")
        print(f"{script.name}: {wall:.1f} s, figure: {figure.name if figure else 'none'}")
    return failed


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
