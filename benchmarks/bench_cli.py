"""Command-line start-up (issue 16): ``python benchmarks/bench_cli.py [--reps N | --quick]``.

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


def _time(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of one run of ``cmd``, s."""
    t = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    err = p.stderr.read()
    _, status, ru = os.wait4(p.pid, 0)
    dt = time.perf_counter() - t
    p.returncode = os.waitstatus_to_exitcode(status)
    p.stderr.close()
    if p.returncode != 0:
        raise RuntimeError(f"{cmd} failed: {err[-600:].decode(errors='replace')}")
    return dt, ru.ru_utime + ru.ru_stime


def _time_tty(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """:func:`_time` with stdout on a pseudo-terminal (rich prints the coloured tables)."""
    import pty

    master, slave = pty.openpty()
    t = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=slave, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, env=env)
    os.close(slave)
    while True:
        try:
            if not os.read(master, 1 << 16):
                break
        except OSError:  # the terminal closed with the process
            break
    _, status, ru = os.wait4(p.pid, 0)
    dt = time.perf_counter() - t
    os.close(master)
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise RuntimeError(f"{cmd} failed on a terminal")
    return dt, ru.ru_utime + ru.ru_stime


TTY = "stiffopt optimise drill_hole.yaml  (table, on a terminal)"


def measure(reps: int = 5) -> tuple[dict[str, float], dict[str, float]]:
    """Best wall time and best CPU time (s) of every stage and command, ``reps`` interleaved
    rounds."""
    env = _env()
    py = sys.executable
    cmds = {label: [py, "-c", code] for label, code in STAGES}
    cmds["stiffopt optimise drill_hole.yaml  (table)"] = [py, "-c", CLI, "optimise", HOLE]
    cmds["stiffopt optimise drill_hole.yaml --json"] = [py, "-c", CLI, "optimise", HOLE, "--json"]
    cmds["stiffopt --help"] = [py, "-c", CLI, "--help"]
    cmds["stiffopt --version"] = [py, "-c", CLI, "--version"]
    cmds[TTY] = cmds["stiffopt optimise drill_hole.yaml  (table)"]
    for c in cmds.values():  # bytecode written, caches warm
        _time(c, env)
    best = {k: float("inf") for k in cmds}
    cpu = dict(best)
    for _ in range(reps):
        for k, c in cmds.items():
            w, u = (_time_tty if k == TTY else _time)(c, env)
            best[k], cpu[k] = min(best[k], w), min(cpu[k], u)
    return best, cpu


def main() -> int:
    reps = (int(sys.argv[sys.argv.index("--reps") + 1]) if "--reps" in sys.argv
            else 3 if "--quick" in sys.argv else 7)
    wall, cpu = measure(reps)
    peer = "import stiffopt  [the peer]"
    hole, js = "stiffopt optimise drill_hole.yaml  (table)", "stiffopt optimise drill_hole.yaml --json"
    print(f"stiffopt optimise examples/drill_hole.yaml: where the time goes (best of {reps} interleaved "
          f"fresh processes; load {os.getloadavg()[0]:.1f}); CPU time (user + system) is steadier "
          "than wall time on a loaded machine")
    print(f"  {'stage (each does all of the previous ones, then more)':66s} {'CPU':>8s} {'wall':>8s}")
    prev_c = prev_w = 0.0
    for label, _ in STAGES:
        print(f"  {label:66s} +{(cpu[label] - prev_c) * 1e3:5.0f} ms +{(wall[label] - prev_w) * 1e3:5.0f} ms"
              f"   (total CPU {cpu[label]:.3f} s)")
        prev_c, prev_w = cpu[label], wall[label]
    for k in (hole, js):
        print(f"  {k + ': parsing, output':66s} +{(cpu[k] - prev_c) * 1e3:5.0f} ms +{(wall[k] - prev_w) * 1e3:5.0f} ms"
              f"   (total CPU {cpu[k]:.3f} s)")
    print(f"peer: python -c 'import stiffopt': wall {wall[peer]:.3f} s, CPU {cpu[peer]:.3f} s")
    floor = "pinocchio (+ coal)"
    print(f"  {'the floor: imports the command needs before any work (to pinocchio)':44s} wall {wall[floor]:.3f} s = "
          f"{wall[floor] / wall[peer]:.2f}x the peer, CPU {cpu[floor]:.3f} s = {cpu[floor] / cpu[peer]:.2f}x")
    for k, goal in ((hole, " (goal <= 2.5x)"), (TTY, ""), (js, ""), ("stiffopt --help", ""), ("stiffopt --version", "")):
        print(f"  {k:44s} wall {wall[k]:.3f} s = {wall[k] / wall[peer]:.2f}x the peer, "
              f"CPU {cpu[k]:.3f} s = {cpu[k] / cpu[peer]:.2f}x{goal}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
