"""`make bench`: run every bench/bench_*.py and print one JSON document.

Each module exposes ``run() -> dict``: its numbers and, in the same run, the baseline they are
compared with. Benchmarks measure; they never assert.
"""

from __future__ import annotations

import importlib.util
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np


def main(argv: list[str]) -> int:
    here = Path(__file__).parent
    only = set(argv)
    results = {"machine": {"python": platform.python_version(), "numpy": np.__version__,
                           "processor": platform.processor() or platform.machine()}}
    for path in sorted(here.glob("bench_*.py")):
        name = path.stem.removeprefix("bench_")
        if only and name not in only:
            continue
        spec = importlib.util.spec_from_file_location(path.stem, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        t0 = time.perf_counter()
        results[name] = mod.run()
        results[name]["bench_wall_time_s"] = round(time.perf_counter() - t0, 3)
        print(f"bench {name}: done in {results[name]['bench_wall_time_s']} s", file=sys.stderr)
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
