"""Run the quick benchmarks in turn (``make bench``).

``bench_fleet.py`` (minutes, several GiB per worker) and ``bench_big_frame.py`` (its
all-at-once run needs 11 GiB) are run by hand.
"""

import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
for name in ("bench_io", "bench_evaluate", "bench_features", "bench_training"):
    print(f"\n== {name}")
    runpy.run_path(str(HERE / f"{name}.py"), run_name="__main__")
