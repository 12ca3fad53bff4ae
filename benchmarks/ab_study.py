"""A against B: the paper study's wall time under two source trees, interleaved.

On a shared machine the speed of the host drifts by tens of percent within minutes, so two
benchmark passes taken one after the other compare the host as much as the code. This runs
one controller's study alternately under each tree (``PYTHONPATH=TREE``, a fresh process
each time: warm-up, then ``--repeats`` runs, the best kept), ``--rounds`` times, and prints
each tree's best and median of those bests, their ratio, and the median of the two trees'
ratio within a round (the two processes of a round ran seconds apart):

    git worktree add /tmp/base HEAD      # the tree to compare against
    .venv/bin/python benchmarks/ab_study.py /tmp/base . --controller full --rounds 6

Not part of ``make bench``. The first process of a tree compiles its Numba kernels (a
minute); run once with ``--rounds 1`` first if the tree's cache is cold.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

#: The child: warm up, run the study ``repeats`` times, print the best wall time [s].
CHILD = """
import sys, warnings
warnings.simplefilter("ignore")
from qbss_pin.studies.scenario import load_scenario, with_horizon
from qbss_pin.studies.study import run_controller
scenario_name, name, repeats = sys.argv[1], sys.argv[2], int(sys.argv[3])
scenario = load_scenario(scenario_name)
run_controller(with_horizon(scenario, 0.05), name, progress=False)
walls = [run_controller(scenario, name, progress=False).metadata["wall_time_s"]
         for _ in range(repeats)]
import os, qbss_pin
print(os.path.dirname(qbss_pin.__file__), min(walls))
"""


def best_wall(tree: Path, scenario: str, controller: str, repeats: int) -> float:
    """The best of ``repeats`` study runs [s] in a fresh process importing ``tree``'s package."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(  # -P: no current directory on the path, so PYTHONPATH decides
        [sys.executable, "-P", "-c", CHILD, scenario, controller, str(repeats)],
        env=env,
        cwd=tree,
        check=True,
        capture_output=True,
        text=True,
    )
    package, wall = out.stdout.split()[-2:]
    if Path(package).resolve() != (tree / "qbss_pin").resolve():
        raise RuntimeError(f"the child imported {package}, not the package of {tree}")
    return float(wall)


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path, help="first source tree (holds qbss_pin/)")
    parser.add_argument("b", type=Path, help="second source tree")
    parser.add_argument("--controller", default="full")
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    trees = {"A": args.a.resolve(), "B": args.b.resolve()}
    for label, tree in trees.items():
        if not (tree / "qbss_pin" / "__init__.py").is_file():
            parser.error(f"{label} = {tree}: no qbss_pin package there")
    bests: dict[str, list[float]] = {"A": [], "B": []}
    for k in range(args.rounds):
        for label, tree in trees.items():
            bests[label].append(best_wall(tree, args.scenario, args.controller, args.repeats))
        print(f"  round {k + 1}/{args.rounds}: A {bests['A'][-1]:.3f} s, B {bests['B'][-1]:.3f} s")
    figures: dict[str, float] = {}
    print(f"{args.scenario} / {args.controller}, best of {args.repeats} per process:")
    for label, tree in trees.items():
        best, median = min(bests[label]), statistics.median(bests[label])
        figures[f"{label}_best_s"], figures[f"{label}_median_s"] = best, median
        print(f"  {label} ({tree}): best {best:.3f} s, median {median:.3f} s")
    ratio = figures["A_median_s"] / figures["B_median_s"]
    paired = [a / b for a, b in zip(bests["A"], bests["B"], strict=True)]
    faster = sum(r > 1.0 for r in paired)
    print(f"  median A / median B = {ratio:.3f} (above 1: B is faster)")
    print(
        f"  A / B within a round: median {statistics.median(paired):.3f}, "
        f"B faster in {faster} of {len(paired)} rounds"
    )
    figures["ratio"], figures["paired_ratio"] = ratio, statistics.median(paired)
    return figures


if __name__ == "__main__":
    main()
