"""Meshcat from Python: a live viewer in the browser, and one HTML file that plays offline.

Two runs (the paper's Section 3 and Section 4 controllers) overlay in one scene, each in its
own colour, with the desired path and the travelled paths. The live viewer starts a local
Meshcat server bound to 127.0.0.1, prints its URL (open it in a browser; nothing opens one
for you) and plays the runs; leaving the ``with`` block shuts the server down. The HTML
file embeds Meshcat and the whole animation: send it, open it anywhere, no server needed.

Run: python examples/meshcat_viewer.py [OUTPUT_FOLDER] [--wait]
With `--wait` the live viewer stays open until you press Enter.
"""

import sys
from pathlib import Path

import qbss_pin as qp

args = [a for a in sys.argv[1:] if a != "--wait"]
out = Path(args[0] if args else "out/examples/meshcat_viewer")
out.mkdir(parents=True, exist_ok=True)

scenario = qp.load_scenario("paper")
runs = {name: qp.simulate_scenario(scenario, name, horizon=3.0) for name in ("full", "observer")}
cell = qp.build_cell(scenario)

# Offline: one self-contained file (about 1 MB plus ~0.1 MB per run and 10 s at 30 fps).
html = qp.write_html(runs, out / "two_runs.html", fps=30.0, forces="internal", cell=cell)
print(f"offline animation: {html} ({html.stat().st_size / 1e6:.1f} MB); append #t=2 to its "
      "URL to open it paused at 2 s")  # fmt: skip

# Live: a Meshcat server of our own, on this machine only.
with qp.open_viewer(cell=cell, forces="grasp") as viewer:
    print(f"live viewer: {viewer.url}")
    viewer.play(runs, speed=6.0)  # 3 s of simulation in 0.5 s
    viewer.show("observer", 1.5)  # hold the observer's run at t = 1.5 s
    if "--wait" in sys.argv:
        input("press Enter to close the viewer ")
print("viewer closed (its server is gone)")
