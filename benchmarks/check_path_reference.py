"""Four paths the project's tests do not use, planned by ``stiffopt.path`` for seeds 0, 1, 2 and
compared with the independent reference search of ``benchmarks/path_reference.py`` (issue 23):

* ``arc``: 21 holes on an arc behind the base (150..210 deg, r = 0.55 m, z = 0.3 m), past joint 1's
  +-170 deg, drill axis down, max_joint_step 0.2 rad;
* ``horizontal``: 20 holes 10 mm apart with a horizontal drill axis (+x, wall at x = 0.78 m);
* ``tilted``: 30 holes on a rising line with a tilted axis (0.4, 0.2, -0.9);
* ``circle``: a 60-point milling circle (r = 0.08 m) with the milling example's settings.

Drilling: cylinder tolerance 0.5 mm x 5 mm, 50 +- 5 N axial (Gaussian; tolerance metric at the
mean), floor, search.starts 48, objective max. For every run: every configuration on its waypoint
(1e-6 m, tool axis 1e-6), in the limits with margin, within the step limit; the objective against
the reference (ratio; <= 1.01 wanted).

    python benchmarks/check_path_reference.py [arc horizontal tilted circle]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from path_reference import reference_path

from stiffopt.path import path_file_from_dict, plan_path, toolpath_from_setup

PROC = {"tolerance": {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3},
        "wrench": {"type": "gaussian", "mean": [0, 0, -50, 0, 0, 0], "std": [0, 0, 5, 0, 0, 0]}}


def _drilling(points, axis, step=0.2):
    return {"robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}}, "process": PROC, "metric": "tolerance",
            "obstacles": [{"type": "plane", "name": "floor"}], "search": {"seed": 0, "starts": 48},
            "path": {"kind": "drilling", "max_joint_step": step, "retract": 0.01,
                     "waypoints": [{"xyz": list(map(float, p)), "axis": list(map(float, axis))} for p in points]},
            "objective": "max"}


def arc(n=21):
    a = np.radians(np.linspace(150, 210, n))
    return _drilling(np.c_[0.55 * np.cos(a), 0.55 * np.sin(a), np.full(n, 0.3)], [0, 0, -1])


def horizontal(n=20):
    return _drilling(np.c_[np.full(n, 0.78), -0.095 + 0.01 * np.arange(n), np.full(n, 0.40)], [1, 0, 0])


def tilted(n=30):
    ax = np.array([0.4, 0.2, -0.9])
    return _drilling(np.c_[np.full(n, 0.5), -0.15 + 0.01 * np.arange(n), 0.3 + 0.003 * np.arange(n)],
                     ax / np.linalg.norm(ax))


def circle(n=60):
    d = yaml.safe_load((HERE.parent / "examples" / "milling_contour.yaml").read_text())
    t = np.linspace(0, 2 * np.pi * (n - 1) / n, n)
    d["path"]["waypoints"] = [{"xyz": [0.55 + 0.08 * np.cos(a), 0.08 * np.sin(a), 0.20], "axis": [0, 0, -1]}
                              for a in t]
    return d


PATHS = {"arc": arc, "horizontal": horizontal, "tilted": tilted, "circle": circle}


def check(tp, res) -> str:
    T = tp.robot.fk(res.q)
    on = max(np.max(np.linalg.norm(T[:, :3, 3] - tp.T[:, :3, 3], axis=1)),
             np.max(np.linalg.norm(T[:, :3, 2] - tp.T[:, :3, 2], axis=1)))
    lim = bool(np.all(tp.robot.within_limits(res.q, tp.options.limit_margin - 1e-9)))
    steps = np.max(np.abs(np.diff(res.q, axis=0)), axis=1)
    cont = np.ones(tp.W - 1, bool)
    for r in res.reconfigurations:
        cont[r.after] = False
    ok = on < 1e-6 and lim and bool(np.all(steps[cont] <= tp.max_joint_step + 1e-12))
    return f"{'ok' if ok else 'FAILED'} (pose error {on:.1e}, limits {lim}, largest step {steps[cont].max():.4f} rad)"


def main(names) -> int:
    import os

    print(f"load average {os.getloadavg()[0]:.1f} (2 cores)")
    for name in names:
        d = PATHS[name]()
        tp = toolpath_from_setup(path_file_from_dict(d).build())
        t = time.perf_counter()
        try:
            Qr, cr = reference_path(tp)
        except RuntimeError as exc:
            print(f"{name}: {exc}", flush=True)
            continue
        ref = float(tp.metric.cost_from_value(np.max(cr)))
        print(f"{name}: {tp.W} waypoints; reference {ref:.4f} ({time.perf_counter() - t:.0f} s, largest step "
              f"{np.max(np.abs(np.diff(Qr, axis=0))):.4f} rad)", flush=True)
        for seed in (0, 1, 2):
            d = PATHS[name]()
            d["search"]["seed"] = seed
            setup = path_file_from_dict(d).build()
            tp = toolpath_from_setup(setup)
            t = time.perf_counter()
            res = plan_path(tp, samples=setup.path.samples, refine_iters=setup.path.refine_iters)
            print(f"  seed {seed}: stiffopt {res.objective:.4f}  ratio to reference {res.objective / ref:.4f}  "
                  f"lower bound {res.lower_bound:.4f}  {time.perf_counter() - t:.1f} s  {check(tp, res)}; "
                  f"{res.certificate.statement[:160]}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:] or list(PATHS)))
