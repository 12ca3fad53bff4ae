"""Run every benchmark in this folder (``make bench``) and print their figures."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path


def main() -> int:
    here = Path(__file__).resolve().parent
    sys.path.insert(0, str(here))  # the benchmarks share pinocchio_floor
    for path in sorted(here.glob("bench_*.py")):
        spec = importlib.util.spec_from_file_location(path.stem, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[path.stem] = module  # importable by name (spawned processes pickle by it)
        spec.loader.exec_module(module)
        print(f"== {path.name}")
        module.main()
    return 0


if __name__ == "__main__":
    sys.exit(main())
