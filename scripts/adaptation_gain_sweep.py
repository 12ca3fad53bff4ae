"""Where each controller loses stability on the default cell: a sweep over the adaptation gain.

For each controller of the paper study and each adaptation gain Gamma_sigma^-1, run the
``paper`` scenario (20 s, continuous time) and print the RMS tracking error over the last
10 s, the peak voltage after the first second, or the time and quantity of divergence.
This is the evidence behind the ``paper`` scenario's per-controller learning rates
(docs/controllers.md).

Run: ``python scripts/adaptation_gain_sweep.py [--horizon 20] [--out table.md]``
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from qbss_pin.studies.metrics import run_metrics
from qbss_pin.studies.scenario import CONTROLLERS, LearningRates, load_scenario, with_horizon
from qbss_pin.studies.study import run_controller
from qbss_pin.utils.atomic_io import write_text_atomic

GAINS = (0.0, 1e3, 3e3, 1e4, 3e4, 1e5)


def main() -> None:
    """Run the sweep and print (and optionally write) the Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=20.0, help="horizon [s]")
    parser.add_argument("--out", help="also write the table to this Markdown file")
    args = parser.parse_args()
    base = with_horizon(load_scenario("paper"), args.horizon)
    rows = ["| controller | " + " | ".join(f"{g:g}" for g in GAINS) + " |"]
    rows.append("| --- |" + " --- |" * len(GAINS))
    for name in CONTROLLERS:
        cells = []
        for gain in GAINS:
            if gain == 0.0:
                adaptation = replace(base.adaptation, enabled=False)
            else:
                rate = 1.0 / gain
                rates = LearningRates(full=rate, observer=rate, full_filtered=rate)
                adaptation = replace(base.adaptation, learning_rate=rates)
            m = run_metrics(run_controller(replace(base, adaptation=adaptation), name, False))
            if m["diverged"]:
                cell = f"diverges at {m['diverged_at_s']:.3g} s ({m['failure_kind']})"
            else:
                cell = (
                    f"{m['rms_position_error_last_half_m'] * 1e3:.1f} mm, "
                    f"{m['peak_voltage_after_1s_V']:.0f} V"
                )
            cells.append(cell)
            print(f"{name:13s} gain {gain:8g}: {cell}", flush=True)
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    table = "\n".join(rows)
    print(table)
    if args.out:
        write_text_atomic(Path(args.out), table + "\n")


if __name__ == "__main__":
    main()
