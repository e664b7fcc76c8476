"""Run every benchmark script in turn (``make bench``); each writes its table to docs/benchmarks."""

import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = [
    "bench_planners.py",
    "bench_regions.py",
    "bench_peers.py",
    "bench_movingai.py",
    "bench_growth.py",
    "bench_grid.py",
    "bench_ade_scale.py",
    "bench_de_engine.py",
    "bench_costs.py",
    "bench_check.py",
    "bench_voids.py",
    "fig_risk.py",
    "fig_report.py",
]

if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    for name in SCRIPTS:
        print(f"== {name}", flush=True)
        sys.argv = [name]
        runpy.run_path(str(HERE / name), run_name="__main__")
