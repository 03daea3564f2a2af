"""Run every benchmark in this folder, one after the other: ``python benchmarks/run_all.py [--quick]``.

Each benchmark prints per-stage costs next to a baseline timed in the same run, as ratios.
Extra arguments are passed to every benchmark that accepts them (whose source names the option,
e.g. ``--quick``), so that one benchmark's option does not make another one exit with a usage
error; ``bench_kinematics.py`` also measures 10^6 configurations unless ``--quick``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent
ORDER = ["bench_kinematics.py", "bench_stiffness.py", "bench_gchisq.py", "bench_optimise.py", "bench_study.py",
         "bench_path.py", "bench_gravity.py"]


def _accepted(script: Path, args: list[str]) -> list[str]:
    """The options of ``args`` (with their values) that ``script`` mentions in its source."""
    text = script.read_text()
    out: list[str] = []
    keep = False
    for a in args:
        if a.startswith("--"):
            keep = f'"{a.split("=")[0]}"' in text
        if keep:
            out.append(a)
    return out


def main() -> int:
    scripts = [HERE / s for s in ORDER if (HERE / s).exists()]
    scripts += sorted(p for p in HERE.glob("bench_*.py") if p.name not in ORDER)
    failed = 0
    for s in scripts:
        print(f"==== {s.name}", flush=True)
        extra = ["--million"] if s.name == "bench_kinematics.py" and "--quick" not in sys.argv else []
        r = subprocess.run([sys.executable, str(s), *extra, *_accepted(s, sys.argv[1:])])
        failed += r.returncode != 0
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
