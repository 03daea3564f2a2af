"""xacro expansion as data (issue 25): ``python benchmarks/bench_xacro.py [--reps N | --quick]``.

The cost of expanding a third-party xacro file safely (:func:`stiffopt.description.expand_xacro`:
a ``python -I`` child process with rlimits and the whitelist evaluator) next to its peer timed in
the same run, xacro's own in-process ``xacro.process_file`` (Python ``eval``, no bounds) on the
same file. Printed per file: both best-of-N wall times and the ratio; also a bare ``python -I -c
pass`` start-up, the fixed part of the child's cost.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"
FILES = {"ur5 (ros-industrial)": DATA / "ur_description" / "urdf" / "ur5.xacro",
         "fr3 (Franka)": DATA / "franka_description" / "robots" / "fr3" / "fr3.urdf.xacro"}


def main() -> int:
    import os

    import xacro
    from xacro import substitution_args

    from stiffopt.description import expand_xacro, find_package, package_search_dirs

    reps = 2 if "--quick" in sys.argv else (int(sys.argv[sys.argv.index("--reps") + 1])
                                            if "--reps" in sys.argv else 5)
    print(f"load: {os.getloadavg()[0]:.2f} (1-min average) on {os.cpu_count()} cores; best of {reps}")
    start = best_time(lambda: subprocess.run([sys.executable, "-I", "-c", "pass"], check=True), reps)
    print(f"{'python -I -c pass (child start-up)':<36s} {start * 1e3:8.1f} ms")
    for name, path in FILES.items():
        def peer(path=path):
            saved = substitution_args._eval_find
            substitution_args._eval_find = lambda pkg: str(find_package(pkg, [], path))
            try:
                return xacro.process_file(str(path)).toxml()
            finally:
                substitution_args._eval_find = saved

        def ours(path=path):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return expand_xacro(path, None, package_search_dirs())

        assert peer() == ours(), name  # the same URDF
        t_peer, t_ours = best_time(peer, reps), best_time(ours, reps)
        print(f"{name:<36s} xacro in-process {t_peer * 1e3:8.1f} ms   stiffopt (child, safe) "
              f"{t_ours * 1e3:8.1f} ms   ratio {t_ours / t_peer:5.2f}x slower")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
