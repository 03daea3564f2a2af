"""Benchmark of the configuration search (issue 4): ``python benchmarks/bench_optimise.py [--quick]``.

Prints, all measured in this run:

* IK: time per solve and per iteration of the batched numeric IK (compiled loop and numpy path)
  next to two per-seed Python-loop baselines (the numpy solver called one seed at a time, and the
  classic Pinocchio CLIK loop: ``forwardKinematics`` + ``computeJointJacobian`` + ``log6`` + DLS
  step per seed).
* One hole (examples/drill_hole.yaml, and four other holes): median wall time per hole, after a
  warm-up call (numba compilation, imports).
* Scaling with the number of starts: time and best metric vs a dense brute force.
* Quality: best metric found / best of a dense brute-force search (free rotation x IK seeds),
  printed with the relative difference (goal: at most +1e-6; a negative difference means the
  search found a lower metric than the brute force) and the CPU time per hole (goal <= 10 ms).
* Command line (issue 16): ``stiffopt optimise examples/drill_hole.yaml`` warm against a bare
  ``python -c "import stiffopt"`` (goal <= 2.5x), and with an empty kernel cache (a fresh
  ``NUMBA_CACHE_DIR``) against the warm run (goal <= 3x); ``stiffopt warmup`` cold and warm.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))  # the brute-force reference helper

import stiffopt  # noqa: E402
from stiffopt.config import load_task_file  # noqa: E402
from stiffopt.optimise import NumericIK, SearchOptions, Task, optimise  # noqa: E402
from stiffopt.optimise.ik import joint_bounds  # noqa: E402

from brute_force import brute_force  # noqa: E402

QUICK = "--quick" in sys.argv
HOLES = [([0.55, 0.10, 0.25], [0, 0, -1]), ([0.70, 0.20, 0.10], [0, 0.5, -1]),
         ([0.50, -0.40, 0.40], [0, -1, 0]), ([0.40, 0.30, 0.15], [0, 0, -1]),
         ([0.80, -0.10, 0.45], [1, 0, -0.3])]


def pin_clik(robot, T_target, q0, iters):
    """Classic per-seed Pinocchio CLIK (damped Gauss-Newton on log6), fixed iterations."""
    import pinocchio as pin

    model = robot.model
    data = model.createData()
    jid = model.njoints - 1
    fid = model.getFrameId(robot.tip)
    T_j_tcp = model.frames[fid].placement.homogeneous @ robot.T_tip_tcp
    oMdes = pin.SE3(T_target[:3, :3].copy(), T_target[:3, 3].copy()) * pin.SE3(
        np.linalg.inv(T_j_tcp)[:3, :3].copy(), np.linalg.inv(T_j_tcp)[:3, 3].copy())
    q = q0.copy()
    for _ in range(iters):
        pin.forwardKinematics(model, data, q)
        iMd = data.oMi[jid].actInv(oMdes)
        err = pin.log(iMd).vector
        J = pin.computeJointJacobian(model, data, q, jid)
        J = -np.dot(pin.Jlog6(iMd.inverse()), J)
        v = -J.T.dot(np.linalg.solve(J.dot(J.T) + 1e-6 * np.eye(6), err))
        q = np.clip(pin.integrate(model, q, v), robot.lower, robot.upper)
    return q


def bench_ik(robot):
    rng = np.random.default_rng(0)
    lo, hi = joint_bounds(robot, 0.1)
    B = 160
    qt = lo + (hi - lo) * rng.random((B, robot.n))
    T = robot.fk(qt)
    seeds = lo + (hi - lo) * rng.random((B, robot.n))
    iters = 40
    # fixed iterations (tolerance 0): a fair per-iteration cost for every variant
    ikc = NumericIK(max_iter=iters, tol_pos=0.0, tol_rot=0.0, compiled=True)
    ikn = NumericIK(max_iter=iters, tol_pos=0.0, tol_rot=0.0, compiled=False)
    ikc.solve(robot, T[:4], seeds[:4])  # compile
    reps = 3 if QUICK else 7
    t_c = min(_time(lambda: ikc.solve(robot, T, seeds)) for _ in range(reps)) / B
    t_n = min(_time(lambda: ikn.solve(robot, T, seeds)) for _ in range(reps)) / B
    nb = 16 if QUICK else 40
    t_loop = _time(lambda: [ikn.solve(robot, T[i:i + 1], seeds[i:i + 1]) for i in range(nb)]) / nb
    t_pin = _time(lambda: [pin_clik(robot, T[i], seeds[i], iters) for i in range(nb)]) / nb
    _, ok = NumericIK(max_iter=iters).solve(robot, T, seeds)
    print(f"IK ({iters} iterations, {B} seeds, success {ok.mean():.0%} from random seeds):")
    print(f"  batched NumericIK, compiled loop  {t_c * 1e6:8.1f} us/solve  {t_c / iters * 1e6:6.2f} us/iteration")
    print(f"  batched NumericIK, numpy          {t_n * 1e6:8.1f} us/solve  {t_n / iters * 1e6:6.2f} us/iteration"
          f"  (compiled is {t_n / t_c:.1f}x faster)")
    print(f"  baseline per-seed loop, numpy     {t_loop * 1e6:8.1f} us/solve  ratio {t_loop / t_c:7.1f}x")
    print(f"  baseline per-seed Pinocchio CLIK  {t_pin * 1e6:8.1f} us/solve  ratio {t_pin / t_c:7.1f}x")


def _time(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def bench_holes():
    tf = load_task_file(HERE.parent / "examples" / "drill_hole.yaml")
    s = tf.build()
    run = lambda task, seed, **kw: optimise(s.robot, task, s.metric, s.process, s.obstacles,  # noqa: E731
                                            SearchOptions(**{**s.options.__dict__, "seed": seed, **kw}))
    run(s.tasks[0], 99)  # warm-up: numba compilation, imports
    reps = 5 if QUICK else 11
    times, cpu, res = [], [], None
    for seed in range(reps):
        t, c = time.perf_counter(), time.process_time()
        res = run(s.tasks[0], seed)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    med = statistics.median(times)
    print(f"one hole (examples/drill_hole.yaml, {s.options.starts} starts, floor + self-collision):")
    print(f"  median {med * 1e3:7.1f} ms per hole wall, {statistics.median(cpu) * 1e3:.1f} ms CPU (goal <= 10 ms) "
          f"(min {min(times) * 1e3:.1f}, max {max(times) * 1e3:.1f}, "
          f"{reps} seeds); evaluated {res.evaluated} configurations, "
          f"{res.stats.get('collision_checks', 0)} collision checks, best {res.best.metric:.4f}, "
          f"worst {res.worst.metric:.4f} ({res.ratio:.1f}x)")
    other = []
    for p, a in HOLES[1:]:
        task = Task.drill(p, a)
        t = time.perf_counter()
        r = run(task, 0)
        other.append(time.perf_counter() - t)
    print(f"  median {statistics.median(other) * 1e3:7.1f} ms per hole over {len(other)} other holes")
    return s, run


def bench_scaling_and_quality(s, run):
    n_rot, n_seeds = (60, 50) if QUICK else (120, 100)
    holes = HOLES[:3] if QUICK else HOLES
    bf = {}
    for k, (p, a) in enumerate(holes):
        task = Task.drill(p, a)
        t = time.perf_counter()
        bf[k] = brute_force(s.robot, task, s.metric, s.process, n_rot=n_rot, n_seeds=n_seeds,
                            limit_margin=s.options.limit_margin,
                            singularity_margin=s.options.singularity_margin)
        bf_time = time.perf_counter() - t
    print(f"quality vs brute force ({n_rot} rotations x {n_seeds} IK seeds = {n_rot * n_seeds} solves per "
          f"hole, {bf_time:.1f} s per hole; no collisions in either):")
    worst_ratio = 0.0
    for k, (p, a) in enumerate(holes):
        c0 = time.process_time()
        r = optimise(s.robot, Task.drill(p, a), s.metric, s.process,
                     options=SearchOptions(seed=0, self_collision=False))
        cpu = time.process_time() - c0
        ratio = r.best.cost / bf[k][0]
        worst_ratio = max(worst_ratio, ratio)
        print(f"  hole {p} axis {a}: optimise {r.best.metric:.7f} in {cpu * 1e3:5.1f} ms CPU  brute force "
              f"{bf[k][0]:.7f}  relative difference {ratio - 1:+.1e} (goal <= +1e-6; negative: lower than brute force; "
              f"{bf[k][3]} feasible brute-force samples)")
    print(f"  worst ratio best/brute-force over {len(holes)} holes: {worst_ratio:.7f} (goal <= 1 + 1e-6)")
    print("scaling with the number of starts (examples/drill_hole.yaml, median over seeds):")
    for starts in (20, 40, 80, 160, 320, 640):
        ts, cs, ms, ev = [], [], [], []
        for seed in range(3 if QUICK else 5):
            t, c = time.perf_counter(), time.process_time()
            r = run(s.tasks[0], seed, starts=starts)
            ts.append(time.perf_counter() - t)
            cs.append(time.process_time() - c)
            ms.append(r.best.cost / bf[0][0] if r.reachable else float("nan"))
            ev.append(r.evaluated)
        print(f"  starts {starts:4d}: {statistics.median(ts) * 1e3:7.1f} ms per hole wall, "
              f"{statistics.median(cs) * 1e3:6.1f} ms CPU, {int(statistics.median(ev)):5d} evaluated, "
              f"best/brute-force worst over seeds {max(ms):.5f}")


def _wall(cmd, env=None, reps=3) -> float:
    import os
    import subprocess

    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        # bytecode writing allowed, as after any install (else each run recompiles stiffopt's sources)
        full = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        r = subprocess.run(cmd, capture_output=True, text=True, env={**full, **(env or {})})
        best = min(best, time.perf_counter() - t)
        if r.returncode != 0:
            raise RuntimeError(f"{cmd} failed: {r.stderr[-400:]}")
    return best


def bench_cli() -> None:
    import shutil
    import tempfile

    exe = [sys.executable, "-c", "from stiffopt.cli import run; run()"]  # the console script's body
    hole = str(HERE.parent / "examples" / "drill_hole.yaml")
    _wall([*exe, "optimise", hole], reps=1)
    t_imp = t_warm = float("inf")
    for _ in range(5):  # interleaved with its peer: the same machine load for both
        t_imp = min(t_imp, _wall([sys.executable, "-c", "import stiffopt"], reps=1))
        t_warm = min(t_warm, _wall([*exe, "optimise", hole], reps=1))
    t_help = _wall([*exe, "--help"])
    try:
        t_ver = _wall([*exe, "--version"])
    except RuntimeError:  # older checkouts have no --version
        t_ver = float("nan")
    t_cold = float("inf")
    for _ in range(3):  # each with its own empty cache
        tmp = tempfile.mkdtemp(prefix="stiffopt-cold-")
        try:
            t_cold = min(t_cold, _wall([*exe, "optimise", hole], env={"NUMBA_CACHE_DIR": tmp}, reps=1))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    tmp = tempfile.mkdtemp(prefix="stiffopt-cold-")
    try:
        try:
            t_wu_cold = _wall([*exe, "warmup"], env={"NUMBA_CACHE_DIR": tmp}, reps=1)
            t_wu_warm = _wall([*exe, "warmup"], env={"NUMBA_CACHE_DIR": tmp}, reps=1)
        except RuntimeError:  # older checkouts have no warmup command
            t_wu_cold = t_wu_warm = float("nan")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("command line, one hole (stiffopt optimise examples/drill_hole.yaml), best wall time:")
    print(f"  warm {t_warm:.2f} s   bare python -c 'import stiffopt' {t_imp:.2f} s   ratio {t_warm / t_imp:.2f}x "
          f"(goal <= 2.5x)")
    print(f"  empty kernel cache {t_cold:.2f} s   warm {t_warm:.2f} s   ratio {t_cold / t_warm:.2f}x (goal <= 3x)")
    print(f"  stiffopt --help {t_help:.2f} s ({t_help / t_imp:.2f}x), stiffopt --version {t_ver:.2f} s "
          f"({t_ver / t_imp:.2f}x) against the bare import; breakdown: benchmarks/bench_cli.py")
    print(f"  stiffopt warmup: empty cache {t_wu_cold:.1f} s (compiles every kernel), cached {t_wu_warm:.2f} s")


def main() -> int:
    robot = stiffopt.load_robot("iiwa14", tool=np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.2],
                                                         [0, 0, 0, 1.0]]))
    import os

    print(f"stiffopt {stiffopt.__version__}: configuration search benchmark{' (quick)' if QUICK else ''}; "
          f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} cores")
    bench_ik(robot)
    s, run = bench_holes()
    bench_scaling_and_quality(s, run)
    if "--no-cli" not in sys.argv:
        bench_cli()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
