"""Benchmark of whole toolpaths (issues 17, 23): ``python benchmarks/bench_path.py [--quick] [--long]
[--before SRC]``.

**Before / after (issue 23), same run.** ``examples/drill_pattern.yaml``,
``examples/milling_contour.yaml`` and a branch-switching arc (21 holes behind the base, 150..210
deg, past joint 1's limit, where the best path is on the mirrored branch) are planned by this
tree's ``stiffopt`` and by the code at ``--before SRC`` (a ``src`` folder of an older commit, e.g.
``git archive 2ef5534 src | tar -x -C /tmp/path_before``), each in its own process after a warm-up
(numba compilation), seeds 0, 1 and 2: wall time (ratio after/before), objective / lower bound.

The older benchmark of issue 17 (``--long``):

Two paths with the bundled iiwa14 (examples/drill_pattern.yaml and examples/milling_contour.yaml
settings, more waypoints):

* a drilling line of 100 holes (3 mm pitch, drill axis down, tool retracted between holes),
* a milling contour of 200 waypoints (a circle of radius 0.1 m, ~3 mm apart, force in the path frame).

For each, measured in this run: the wall time of :func:`stiffopt.path.plan_path` next to the same
number of independent :func:`stiffopt.optimise.optimise` calls (the peer: what a program of
independent holes costs today, with the same search settings, which gives no continuity), and the
path objective next to the lower bound (the worst of the per-waypoint optima) and the naive path
(first optimum followed by continuous IK).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import yaml

import stiffopt
from stiffopt.optimise import optimise
from stiffopt.path import path_file_from_dict, plan_path, toolpath_from_setup

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parent / "examples"
QUICK = "--quick" in sys.argv


def drilling(n):
    d = yaml.safe_load((EXAMPLES / "drill_pattern.yaml").read_text())
    d["path"]["waypoints"] = [{"xyz": [0.45 + 0.003 * i, 0.10, 0.25], "axis": [0, 0, -1]} for i in range(n)]
    d["path"].pop("stroke", None)
    return d


def milling(n):
    d = yaml.safe_load((EXAMPLES / "milling_contour.yaml").read_text())
    t = np.linspace(0, 2 * np.pi * (n - 1) / n, n)
    d["path"]["waypoints"] = [{"xyz": [0.55 + 0.1 * np.cos(a), 0.1 * np.sin(a), 0.20], "axis": [0, 0, -1]}
                              for a in t]
    return d


def run(name, d):
    setup = path_file_from_dict(d).build()
    tp = toolpath_from_setup(setup)
    # warm-up (numba compilation, imports) outside the timings
    optimise(tp.robot, tp.tasks[0], tp.metric_at(0), tp.processes[0], options=tp.options, checker=tp.checker)
    t = time.perf_counter()
    indep = []
    for i, task in enumerate(tp.tasks):
        o = tp.options.replace(seed=tp.options.seed + i)
        r = optimise(tp.robot, task, tp.metric_at(i), tp.processes[i], options=o, checker=tp.checker)
        indep.append(r.best.metric if r.reachable else np.nan)
    t_ind = time.perf_counter() - t
    t = time.perf_counter()
    res = plan_path(tp, samples=setup.path.samples, refine_iters=setup.path.refine_iters)
    t_path = time.perf_counter() - t
    s = res.stats
    print(f"{name}: {tp.W} waypoints, {setup.options.starts} starts per waypoint")
    print(f"  time      path {t_path:7.2f} s   baseline {tp.W} independent optimise calls {t_ind:7.2f} s   "
          f"ratio path/baseline {t_path / t_ind:5.2f}x  (sampling {s['sampling_seconds']:.2f} s, graph "
          f"{s['graph_seconds']:.2f} s, refine {s['refine_seconds']:.2f} s; {s['samples']} samples, "
          f"{s['edges']} continuous joins)")
    naive = f"{res.naive:.4f} (objective/naive {res.objective / res.naive:.3f})" if np.isfinite(res.naive) \
        else f"fails: {res.naive_reason}"
    print(f"  objective {res.objective_kind} {res.objective:.4f}   lower bound {res.lower_bound:.4f} "
          f"(objective/bound {res.objective / res.lower_bound:.3f}; independent optima worst "
          f"{np.nanmax(indep):.4f})   naive {naive}")
    print(f"  continuous: {res.continuous} ({len(res.reconfigurations)} reconfigurations); largest joint step "
          f"{res.max_joint_step:.4f} rad (limit {res.step_limit:g})")


def clearance(n, name="iiwa14"):
    """The pruned CollisionChecker.clearance (bounding-sphere lower bounds) against the exhaustive
    minimum over every pair (``min(distances(q))``) on the same n random configurations within the
    joint limits, floor + self collision + tool cylinder (mesh pairs)."""
    from stiffopt.optimise.collision import CollisionChecker, Obstacle

    if name not in stiffopt.robot_names(available_only=True):
        print(f"clearance {name}: not installed, skipped")
        return
    robot = stiffopt.load_robot(name)
    ch = CollisionChecker(robot, [Obstacle.plane(name="floor")], tool_radius=0.02)
    Q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (n, robot.n))
    t0 = time.perf_counter()
    ref = np.array([np.min(ch.distances(q)) for q in Q])
    t1 = time.perf_counter()
    got = ch.clearance(Q)
    t2 = time.perf_counter()
    print(f"clearance {name}: {n} configurations, {ch.n_pairs} pairs: pruned {t2 - t1:.3f} s   baseline exhaustive "
          f"min over pairs {t1 - t0:.3f} s   ratio {(t1 - t0) / max(t2 - t1, 1e-12):.2f}x   "
          f"largest difference {np.max(np.abs(got - ref)):.2e} m")


def arc(n=21):
    a = np.radians(np.linspace(150, 210, n))
    d = yaml.safe_load((EXAMPLES / "drill_pattern.yaml").read_text())
    d["path"]["waypoints"] = [{"xyz": [0.55 * np.cos(x), 0.55 * np.sin(x), 0.3], "axis": [0, 0, -1]} for x in a]
    d["path"].pop("stroke", None)
    return d


CASES = {"drill_pattern.yaml": lambda: yaml.safe_load((EXAMPLES / "drill_pattern.yaml").read_text()),
         "milling_contour.yaml": lambda: yaml.safe_load((EXAMPLES / "milling_contour.yaml").read_text()),
         "branch-switching arc (21 holes)": arc}

CHILD = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from stiffopt.path import path_file_from_dict, plan_path, toolpath_from_setup
cases = json.loads(sys.stdin.read())
# warm-up: numba compilation and imports (every path kind), outside the timings
for name in dict.fromkeys(c[0] for c in cases):
    d = json.loads(json.dumps(next(c[1] for c in cases if c[0] == name)))
    d["path"]["waypoints"] = d["path"]["waypoints"][:3]
    s = path_file_from_dict(d).build(); plan_path(toolpath_from_setup(s), samples=4, refine_iters=2)
out = []
for name, d, seed in cases:
    d["search"]["seed"] = seed
    setup = path_file_from_dict(d).build(); tp = toolpath_from_setup(setup)
    t = time.perf_counter()
    r = plan_path(tp, samples=setup.path.samples, refine_iters=setup.path.refine_iters)
    out.append([name, seed, time.perf_counter() - t, r.objective, r.lower_bound, len(r.reconfigurations)])
print("RESULT" + json.dumps(out))
"""


def before_after(src_before: str) -> None:
    import json
    import os
    import subprocess

    cases = [[name, f(), seed] for name, f in CASES.items() for seed in (0, 1, 2)]
    if QUICK:
        cases = [c for c in cases if c[2] == 0]
    res = {}
    for label, src in (("before", src_before), ("after", str(HERE.parent / "src"))):
        p = subprocess.run([sys.executable, "-c", CHILD, src], input=json.dumps(cases), capture_output=True,
                           text=True, env={**os.environ, "PYTHONPATH": src})
        line = [x for x in p.stdout.splitlines() if x.startswith("RESULT")]
        if not line:
            print(f"{label}: failed\n{p.stderr[-2000:]}")
            return
        res[label] = json.loads(line[0][6:])
    print(f"before/after (issue 23), load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; before = {src_before}")
    print(f"  {'path':34s} seed  time before   after  ratio   objective/bound before   after   reconf. b/a")
    for (n, sd, tb, ob, lb, rb), (_, _, ta, oa, la, ra) in zip(res["before"], res["after"]):
        print(f"  {n:34s} {sd:4d} {tb:8.2f} s {ta:6.2f} s {ta / tb:5.2f}x  {ob:.4f}/{lb:.4f} = {ob / lb:.3f}   "
              f"{oa:.4f}/{la:.4f} = {oa / la:.3f}   {rb}/{ra}")


def main() -> int:
    print(f"stiffopt {stiffopt.__version__}: toolpath benchmark{' (quick)' if QUICK else ''}")
    if "--before" in sys.argv:
        before_after(sys.argv[sys.argv.index("--before") + 1])
    if "--long" in sys.argv:
        for name in ("iiwa14", "ur5"):
            clearance(50 if QUICK else 200, name)
        run("drilling line", drilling(20 if QUICK else 100))
        run("milling contour", milling(40 if QUICK else 200))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
