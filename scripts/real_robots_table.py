"""The acceptance runs of issue 16: the three real-robot studies, their table, the screenshot.

Runs ``qbss-pin run NAME --controller all`` (20 s, continuous time) for ``ur5-pair``,
``panda-pair`` and ``ur5-panda``, reads each ``metrics.json`` and checks the bars: RMS
position error over the last half at most 1 % of the path's width in x for ``observer`` and
``full-filtered`` and 5 % for ``full``; RMS internal-force error at most 0.5 N; peak voltage
after 1 s at most 48 V; no joint outside its position limits; exit status 0; ``run.html`` of
``ur5-pair`` at most 25 MB. It prints the results table and writes it into
docs/real-robots.md (between the ``results`` markers), and, with Chromium installed, takes a
headless screenshot of the ur5-pair observer run into docs/images/real_robots_ur5_pair.png.

Run: ``python scripts/real_robots_table.py [--out out/real-robots] [--no-docs]`` (about 2
minutes on a 2-core machine). Exit status 1 if a bar is missed.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("ur5-pair", "panda-pair", "ur5-panda")
CONTROLLERS = ("observer", "full-filtered", "full")
#: Largest RMS error over the last half as a fraction of the path's width in x.
TRACKING_BAR = {"observer": 0.01, "full-filtered": 0.01, "full": 0.05}
FORCE_BAR_N = 0.5
VOLTAGE_BAR_V = 48.0
HTML_BAR_BYTES = 25e6
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
SCREENSHOT = ROOT / "docs" / "images" / "real_robots_ur5_pair.png"


def _pair(values: list[float | None], fmt: str) -> str:
    return " / ".join("n/a" if v is None else format(v, fmt) for v in values)


def run(name: str, out: Path) -> tuple[int, dict]:
    """``qbss-pin run NAME --controller all``; its exit status and metrics."""
    command = [sys.executable, "-m", "qbss_pin.cli", "run", name, "--controller", "all",
               "--out", str(out), "--force", "--no-progress"]  # fmt: skip
    print("$ qbss-pin " + " ".join(command[3:]), flush=True)
    status = subprocess.run(command, check=False).returncode
    metrics = json.loads((out / "metrics.json").read_text()) if status in (0, 3) else {}
    return status, metrics


def table(results: dict[str, tuple[int, dict, int]]) -> tuple[str, list[str]]:
    """The Markdown table and the list of missed bars."""
    head = (
        "| scenario | controller | RMS error, last half [mm] (% of path width) | max error "
        "[mm] | peak voltage after 1 s [V] | RMS internal-force error [N] | joint-limit "
        "margin, arm 1 / 2 [rad] | peak rate / velocity limit, arm 1 / 2 (after 1 s) | peak "
        "torque / effort limit, arm 1 / 2 (after 1 s) |"
    )
    rows = [head, "| --- " * 9 + "|"]
    missed = []
    for name, (status, metrics, html) in results.items():
        if status != 0:
            missed.append(f"{name}: qbss-pin run exited {status}")
        if name == "ur5-pair" and html > HTML_BAR_BYTES:
            missed.append(f"{name}: run.html is {html / 1e6:.1f} MB")
        for controller in CONTROLLERS:
            m = metrics.get(controller)
            if m is None:
                missed.append(f"{name}/{controller}: no metrics")
                continue
            rms, width = m["rms_position_error_last_half_m"], m["path_width_x_m"]
            fraction = m["rms_position_error_last_half_per_path_width"]
            checks = {
                "tracking": fraction is not None and fraction <= TRACKING_BAR[controller],
                "internal force": (m["rms_internal_force_error_N"] or 1e9) <= FORCE_BAR_N,
                "voltage": (m["peak_voltage_after_1s_V"] or 1e9) <= VOLTAGE_BAR_V,
                "joint limits": m["joints_within_limits"] is True,
                "completed": m["status"] == "completed",
            }
            missed += [f"{name}/{controller}: {k}" for k, ok in checks.items() if not ok]
            rows.append(
                f"| {name} | {controller} | {rms * 1e3:.2f} ({100 * fraction:.2f} % of "
                f"{width * 1e3:.0f} mm) | {m['max_position_error_m'] * 1e3:.1f} | "
                f"{m['peak_voltage_after_1s_V']:.1f} | {m['rms_internal_force_error_N']:.3f} | "
                f"{_pair(m['joint_limit_margin_rad_per_arm'], '.2f')} | "
                f"{_pair(m['peak_joint_rate_fraction_per_arm'], '.2f')} "
                f"({_pair(m['peak_joint_rate_fraction_after_1s_per_arm'], '.2f')}) | "
                f"{_pair(m['peak_joint_torque_fraction_per_arm'], '.2f')} "
                f"({_pair(m['peak_joint_torque_fraction_after_1s_per_arm'], '.2f')}) |"
            )
    sizes = ", ".join(f"{n} {r[2] / 1e6:.1f} MB" for n, r in results.items())
    note = (
        f"\nAll runs 20 s, continuous time, exit status "
        f"{', '.join(str(r[0]) for r in results.values())}; run.html: {sizes}. Bars: RMS error "
        f"<= 1 % (observer, full-filtered) / 5 % (full) of the path's width in x, internal "
        f"force <= {FORCE_BAR_N} N, voltage <= {VOLTAGE_BAR_V:g} V, no joint outside its "
        f"limits: {'all met' if not missed else 'MISSED: ' + '; '.join(missed)}."
    )
    return "\n".join(rows) + "\n" + note, missed


def write_docs(text: str) -> None:
    """Put the table between the markers of docs/real-robots.md."""
    path = ROOT / "docs" / "real-robots.md"
    page = path.read_text()
    start, end = page.index(BEGIN) + len(BEGIN), page.index(END)
    path.write_text(page[:start] + "\n" + text + "\n" + page[end:])
    print(f"wrote the table into {path}")


def screenshot(study: Path) -> None:
    """Headless Chromium picture of the ur5-pair observer run at t = 12 s."""
    from qbss_pin.simulation.result import SimulationResult
    from qbss_pin.viewer.html import write_html

    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        print("no chromium: screenshot skipped")
        return
    page = write_html(
        {"observer": SimulationResult.load(study / "observer" / "result.npz")},
        study / "observer.html",
    )
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run(
            [exe, "--headless", "--no-sandbox", "--disable-gpu",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--no-first-run", f"--user-data-dir={profile}", "--hide-scrollbars",
             "--window-size=1024,768", "--virtual-time-budget=6000",
             f"--screenshot={SCREENSHOT}", page.resolve().as_uri() + "#t=12"],
            check=True, timeout=120, capture_output=True,
        )  # fmt: skip
    print(f"wrote {SCREENSHOT}")


def main() -> int:
    """Run the three studies, print the table, update the docs; 1 if a bar is missed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/real-robots", help="folder of the three studies")
    parser.add_argument("--no-docs", action="store_true", help="do not touch docs/")
    args = parser.parse_args()
    out = Path(args.out)
    results = {}
    for name in SCENARIOS:
        status, metrics = run(name, out / name)
        html = out / name / "run.html"
        results[name] = (status, metrics, html.stat().st_size if html.is_file() else 0)
    text, missed = table(results)
    print(text)
    if not args.no_docs:
        write_docs(text)
        screenshot(out / "ur5-pair")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
