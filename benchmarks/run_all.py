"""Run every benchmark in this folder, one after the other: ``python benchmarks/run_all.py``.

Each benchmark prints per-stage costs next to a baseline timed in the same run, as ratios.
Extra arguments are passed to every benchmark that accepts them (e.g. ``--quick``).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent
ORDER = ["bench_kinematics.py", "bench_stiffness.py", "bench_gchisq.py", "bench_optimise.py", "bench_study.py",
         "bench_path.py"]


def main() -> int:
    scripts = [HERE / s for s in ORDER if (HERE / s).exists()]
    scripts += sorted(p for p in HERE.glob("bench_*.py") if p.name not in ORDER)
    failed = 0
    for s in scripts:
        print(f"==== {s.name}", flush=True)
        extra = ["--million"] if s.name == "bench_kinematics.py" else []
        r = subprocess.run([sys.executable, str(s), *extra, *sys.argv[1:]])
        failed += r.returncode != 0
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
