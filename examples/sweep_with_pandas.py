"""A small sweep from Python, analysed with pandas: object mass x internal-force gain.

The plant's object is made heavier than the controllers' model of it (a cell key: the
controller keeps the nominal 1 kg), on a grid with the internal-force gain K_I of (18),
for the paper's two controllers: 12 runs of 3 s on two local processes. The table streams
to results.csv as runs finish; ``read_sweep_table`` gives it back typed, one row per run.

Run: python examples/sweep_with_pandas.py [OUTPUT_FOLDER]   (default: out/examples/sweep)
"""

import sys
from pathlib import Path

import qbss_pin as qp

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples/sweep")

spec = qp.sweep_from_text("""
name = "mass-and-internal-gain"
scenario = "paper"
controllers = ["full", "observer"]
metrics = ["rms_position_error_last_half_m", "rms_internal_force_error_N",
           "peak_voltage_after_1s_V"]
tracking_bound = 0.02       # [m]: a run succeeds if stable and within 2 cm (RMS, last half)

[set]
"simulation.horizon" = 3.0  # [s]; the regressor keeps the paper's 20 s time scale

[grid]
"cell.object_mass" = [1.0, 2.0, 3.0]  # [kg], the plant's; the controllers assume 1 kg
"gains.k_internal" = [30.0, 100.0]    # K_I
""")
print(f"{spec.name}: {spec.n_runs} runs")
outcome = qp.run_sweep(spec, out, workers=2, force=True, progress=False)
print(f"table: {out / 'results.csv'} ({outcome.counts})")

table = qp.read_sweep_table(out)  # a pandas DataFrame, one row per run
table["rms_error_mm"] = table["rms_position_error_last_half_m"] * 1e3
print("\nRMS position error over the last half [mm]:")
print(table.pivot_table(index="cell.object_mass", columns=["controller", "gains.k_internal"],
                        values="rms_error_mm").round(2).to_string())  # fmt: skip
print("\nRMS internal-force error [N], mean over the masses:")
print(table.groupby(["controller", "gains.k_internal"])["rms_internal_force_error_N"]
      .mean().round(3).to_string())  # fmt: skip
print(f"\n{int(table['success'].sum())} of {len(table)} runs stable and within 2 cm")
