"""The tables and the figure of docs/digital-control.md: the paper's controllers at robots' rates.

Run: ``python scripts/digital_control_table.py [--out out/digital-control] [--quick]``
(about 3-4 minutes on a 2-core machine; ``--quick`` runs only the acceptance table).

1. Acceptance: ``paper-sampled-1khz``, ``ur5-pair-500hz`` and ``panda-pair-1khz`` (each with
   one sample of delay and the digital internal-force law), every controller, 20 s; the same
   with wrist force noise of 0.5 N; and the continuous-time run of the same cell and gains
   (the paper's (18) with ``K_I = 100``), whose tracking error the sampled one is compared with.
2. The frontier on the default cell (``full-filtered``, 5 s): rate x delay x force noise, the
   paper's (18) at 0.8 times its largest stable ``K_I`` (the one-sample bound) against the
   digital law designed for the rate and delay.

Writes ``tables.md`` (the markdown tables) and ``frontier.png`` into the output folder, and
copies the figure to ``docs/images/digital_control_frontier.png``.
"""

from __future__ import annotations

import argparse
import math
import shutil
import warnings
from pathlib import Path

import qbss_pin as qp
from qbss_pin.studies.stability import continuous_twin

SCENARIOS = ("paper-sampled-1khz", "ur5-pair-500hz", "panda-pair-1khz")
CONTROLLERS = ("full", "observer", "full-filtered")
RATES = (250.0, 500.0, 1000.0, 2000.0)
DELAYS = (0, 1)
NOISE = (0.0, 0.5)


def metrics(scenario: qp.Scenario, controller: str) -> dict:
    """``run_metrics`` of one run (warnings silenced: they are reported by the metrics)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return qp.run_metrics(qp.simulate_scenario(scenario, controller))


def _n(value: float | None, fmt: str) -> str:
    return "diverged" if value is None or not math.isfinite(value) else format(value, fmt)


def acceptance_table() -> list[str]:
    """Rows of the acceptance table (markdown)."""
    lines = [
        "| scenario | controller | RMS F_I error after 1 s | max after 1 s "
        "| with 0.5 N noise: RMS | RMS xy error, last half | continuous, same gains | ratio "
        "| peak voltage after 1 s |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name in SCENARIOS:
        scenario = qp.load_scenario(name)
        noisy = qp.with_values(scenario, {"plant.noise.force_std": 0.5})
        twin = continuous_twin(scenario)
        for controller in CONTROLLERS:
            m, mn, mc = (
                metrics(scenario, controller),
                metrics(noisy, controller),
                metrics(twin, controller),
            )
            sampled_xy = m["rms_position_error_last_half_m"]
            continuous_xy = mc["rms_position_error_last_half_m"]
            ratio = sampled_xy / continuous_xy if sampled_xy and continuous_xy else None
            lines.append(
                f"| `{name}` | `{controller}` | "
                f"{_n(m['rms_internal_force_error_after_1s_N'], '.3f')} N | "
                f"{_n(m['max_internal_force_error_after_1s_N'], '.3f')} N | "
                f"{_n(mn['rms_internal_force_error_after_1s_N'], '.3f')} N | "
                f"{_n(sampled_xy and sampled_xy * 1e3, '.2f')} mm | "
                f"{_n(continuous_xy and continuous_xy * 1e3, '.2f')} mm | "
                f"{_n(ratio, '.2f')} | {_n(m['peak_voltage_after_1s_V'], '.1f')} V |"
            )
            print(lines[-1], flush=True)
    return lines


def frontier(out: Path) -> list[str]:
    """Rows of the rate x delay x noise table, and the figure."""
    base = qp.load_scenario("paper-sampled-1khz", ["simulation.horizon=5"])
    motor = qp.DCMotor()
    lines = [
        "| rate | delay | force noise | (18): largest stable K_I | (18) at 0.8x: RMS F_I error "
        "after 1 s | digital: RMS F_I error after 1 s | digital: RMS xy error, last half |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    curves: dict[tuple[str, int, float], list[float]] = {}
    for delay in DELAYS:
        for noise in NOISE:
            for rate in RATES:
                a, bound = qp.internal_force_sample_bound(motor, rate)
                if delay:  # with one sample in flight: (1 - a) G < 1
                    bound = 1.0 / ((1.0 - a) * motor.joint_torque_per_ampere / motor.resistance)
                common = {
                    "simulation.rate": rate,
                    "simulation.delay_samples": delay,
                    "plant.noise.force_std": noise,
                    "plant.noise.rate": rate,
                }
                k_internal = 0.8 * bound
                proportional = {"gains.internal_force_law": "paper", "gains.k_internal": k_internal}
                paper = qp.with_values(base, {**common, **proportional})
                digital = qp.with_values(base, common)
                mp, md = metrics(paper, "full-filtered"), metrics(digital, "full-filtered")
                fp = mp["rms_internal_force_error_after_1s_N"]
                fd = md["rms_internal_force_error_after_1s_N"]
                curves.setdefault(("(18)", delay, noise), []).append(fp or math.nan)
                curves.setdefault(("digital", delay, noise), []).append(fd or math.nan)
                xy = md["rms_position_error_last_half_m"]
                lines.append(
                    f"| {rate:g} Hz | {delay} | {noise:g} N | {bound:.3f} | {_n(fp, '.3f')} N | "
                    f"{_n(fd, '.4f')} N | {_n(xy and xy * 1e3, '.2f')} mm |"
                )
                print(lines[-1], flush=True)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.2))
    ax = fig.subplots()
    for (law, delay, noise), values in curves.items():
        style = "-" if law == "digital" else "--"
        marker = "o" if delay == 0 else "s"
        ax.semilogy(RATES, values, style, marker=marker,
                    label=f"{law}, delay {delay}, noise {noise:g} N")  # fmt: skip
    ax.set_xscale("log")
    ax.set_xticks(RATES, [f"{r:g}" for r in RATES])
    ax.minorticks_off()
    ax.set_xlabel("controller rate [Hz]")
    ax.set_ylabel("RMS internal-force error after 1 s [N]")
    ax.set_title("full-filtered on the default cell, 5 s")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "frontier.png"
    fig.savefig(path, dpi=90)
    return lines


def main() -> None:
    """Write the tables and the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/digital-control", help="output folder")
    parser.add_argument("--quick", action="store_true", help="the acceptance table only")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = acceptance_table()
    if not args.quick:
        lines += ["", *frontier(out)]
        images = Path(__file__).resolve().parents[1] / "docs" / "images"
        shutil.copyfile(out / "frontier.png", images / "digital_control_frontier.png")
    (out / "tables.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {out / 'tables.md'}")


if __name__ == "__main__":
    main()
