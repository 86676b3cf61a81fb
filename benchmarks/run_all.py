"""Run every benchmark in turn (``make bench``)."""

import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
for name in ("bench_io", "bench_evaluate", "bench_features", "bench_training"):
    print(f"\n== {name}")
    runpy.run_path(str(HERE / f"{name}.py"), run_name="__main__")
