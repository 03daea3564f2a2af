"""Benchmark of whole toolpaths (issue 17): ``python benchmarks/bench_path.py [--quick]``.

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

import dataclasses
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
        o = dataclasses.replace(tp.options, seed=tp.options.seed + i)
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


def main() -> int:
    print(f"stiffopt {stiffopt.__version__}: toolpath benchmark{' (quick)' if QUICK else ''}")
    for name in ("iiwa14", "ur5"):
        clearance(50 if QUICK else 200, name)
    run("drilling line", drilling(20 if QUICK else 100))
    run("milling contour", milling(40 if QUICK else 200))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
