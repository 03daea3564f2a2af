"""Command-line start-up (issue 16): ``python benchmarks/bench_cli.py [--reps N]``.

Where the wall time of ``stiffopt optimise examples/drill_hole.yaml`` goes, as a staircase of
fresh processes that each do a little more of what the command does (same order). Every stage is
timed ``--reps`` times, all stages interleaved, and the best time is kept; a stage's cost is its
best time minus the previous stage's best time. Also ``stiffopt --help`` and ``stiffopt --version``.
Every figure is printed next to the peer of the same run, a bare ``python -c "import stiffopt"``.

The processes are started with bytecode writing allowed (``PYTHONDONTWRITEBYTECODE`` removed from
their environment), as after any installation: otherwise every run compiles stiffopt's sources
again and the figure measures the compiler.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
HOLE = str(HERE.parent / "examples" / "drill_hole.yaml")
CLI = "from stiffopt.cli import run; run()"

_OPT = "from stiffopt.cli import load_commands; load_commands('optimise')\n"
_PREP = ("from stiffopt.config import load_task_file\n"
         f"tf = load_task_file({HOLE!r})\n")
_BUILD = ("from stiffopt import kinematics as kin\n"
          "s = tf.build()\n"
          "kin.set_compiled(False)\n")
_RUN = ("from stiffopt.optimise import optimise\n"
        "r = optimise(s.robot, s.tasks[0], s.metric, s.process, s.obstacles, s.options)\n")

#: (label, python -c code); each stage does everything the previous one did, then more
STAGES = [
    ("python start-up (python -c pass)", "pass"),
    ("numpy", "import numpy"),
    ("import stiffopt  [the peer]", "import stiffopt"),
    ("typer + the optimise command module", "import stiffopt\n" + _OPT),
    ("pydantic (typer's option parsing, the config models)", "import stiffopt\n" + _OPT + "import typer._adapters\n"),
    ("pinocchio (+ coal)", "import stiffopt\n" + _OPT + "import typer._adapters, pinocchio\n"),
    ("config module, yaml, read the task file", "import stiffopt\n" + _OPT + "import typer._adapters, pinocchio\n" + _PREP),
    ("build: robot (URDF, collision model), process, metric, obstacles",
     "import stiffopt\n" + _OPT + "import typer._adapters, pinocchio\n" + _PREP + _BUILD),
    ("the search (numpy path, as the CLI runs one hole)",
     "import stiffopt\n" + _OPT + "import typer._adapters, pinocchio\n" + _PREP + _BUILD + _RUN),
]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def _time(cmd: list[str], env: dict[str, str]) -> float:
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t
    if r.returncode != 0:
        raise RuntimeError(f"{cmd} failed: {r.stderr[-600:]}")
    return dt


def measure(reps: int = 5) -> dict[str, float]:
    """Best wall time (s) of every stage and command, ``reps`` interleaved rounds."""
    env = _env()
    py = sys.executable
    cmds = {label: [py, "-c", code] for label, code in STAGES}
    cmds["stiffopt optimise drill_hole.yaml  (table)"] = [py, "-c", CLI, "optimise", HOLE]
    cmds["stiffopt optimise drill_hole.yaml --json"] = [py, "-c", CLI, "optimise", HOLE, "--json"]
    cmds["stiffopt --help"] = [py, "-c", CLI, "--help"]
    cmds["stiffopt --version"] = [py, "-c", CLI, "--version"]
    for c in cmds.values():  # bytecode written, caches warm
        _time(c, env)
    best = {k: float("inf") for k in cmds}
    for _ in range(reps):
        for k, c in cmds.items():
            best[k] = min(best[k], _time(c, env))
    return best


def main() -> int:
    reps = int(sys.argv[sys.argv.index("--reps") + 1]) if "--reps" in sys.argv else 5
    best = measure(reps)
    peer = best["import stiffopt  [the peer]"]
    print(f"stiffopt optimise examples/drill_hole.yaml: where the time goes (best of {reps}, fresh "
          f"processes; load {os.getloadavg()[0]:.1f})")
    prev = 0.0
    for label, _ in STAGES:
        t = best[label]
        print(f"  {label:66s} +{(t - prev) * 1e3:6.0f} ms  (total {t:.3f} s)")
        prev = t
    for k in ("stiffopt optimise drill_hole.yaml  (table)", "stiffopt optimise drill_hole.yaml --json"):
        print(f"  {k:66s} +{(best[k] - prev) * 1e3:6.0f} ms  (total {best[k]:.3f} s: typer parsing, output)")
    print(f"peer: python -c 'import stiffopt' {peer:.3f} s")
    for k, goal in (("stiffopt optimise drill_hole.yaml  (table)", " (goal <= 2.5x)"),
                    ("stiffopt optimise drill_hole.yaml --json", ""), ("stiffopt --help", ""),
                    ("stiffopt --version", "")):
        print(f"  {k:44s} {best[k]:.3f} s = {best[k] / peer:.2f}x the peer{goal}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
