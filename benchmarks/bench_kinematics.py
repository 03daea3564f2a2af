"""Per-configuration cost of stiffopt's batched path against the naive per-configuration baseline.

Baseline (timed in the same run): a Python loop calling Pinocchio's ``computeFrameJacobian`` per
configuration (TCP frame, LOCAL axes), then numpy for ``J C_q J^T``, the deflection and the metric.

Also (issue 16), each against its peer timed in the same run:

* single calls (one configuration through the public API: ``robot.compliance(q)``,
  ``metrics.tolerance(robot.compliance(q, axes="tcp"), T, F)``, ``robot.deflection(q, F)``) against
  the Pinocchio per-configuration loop (``computeFrameJacobian`` + ``J C_q J^T`` + numpy), goal
  <= 1.5x;
* the public two-step path (``robot.compliance`` then ``metrics.tolerance``) against the fused
  ``batch.tolerance_metric`` at every batch size, time and peak memory, goal <= 2x;
* batched ``q -> m`` per configuration on one core (goal <= 0.12 us) and on every core.

Run: ``python benchmarks/bench_kinematics.py [--n 200000] [--million]``
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time, line  # noqa: E402

import stiffopt  # noqa: E402
from stiffopt import batch, kinematics as kin  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200_000, help="batch size for stiffopt's path")
    ap.add_argument("--baseline-n", type=int, default=3000, help="configurations in the baseline loop")
    ap.add_argument("--million", action="store_true", help="also measure 1,000,000 configurations")
    ap.add_argument("--single", action="store_true",
                    help="only the single-configuration and two-step comparisons (quick)")
    args = ap.parse_args()

    T_flange_tcp = np.eye(4)
    T_flange_tcp[2, 3] = 0.20
    robot = stiffopt.load_robot("iiwa14", tool=T_flange_tcp)
    rng = np.random.default_rng(0)
    q = robot.lower + (robot.upper - robot.lower) * rng.random((args.n, robot.n))
    qb = q[: args.baseline_n]
    eps, l = 0.5e-3, 5e-3
    T_tol = np.zeros((6, 6))
    T_tol[0, 0] = T_tol[1, 1] = 2 / eps**2
    T_tol[0, 4] = T_tol[4, 0] = l / eps**2
    T_tol[1, 3] = T_tol[3, 1] = -l / eps**2
    T_tol[3, 3] = T_tol[4, 4] = l**2 / eps**2  # thesis C.17
    F = np.array([0, 0, -50.0, 0, 0, 0])
    S = np.diag([0, 0, 25.0, 0, 0, 0])
    c = robot.joint_compliance

    # baseline: Pinocchio per configuration
    model = pin.Model(robot.model)
    fid_tip = model.getFrameId(robot.tip)
    fr = model.frames[fid_tip]
    model.addFrame(pin.Frame("tcp", fr.parentJoint, fid_tip, fr.placement * pin.SE3(T_flange_tcp),
                             pin.FrameType.OP_FRAME))
    fid = model.getFrameId("tcp")
    data = model.createData()
    LOCAL = pin.ReferenceFrame.LOCAL

    def base_jac():
        for x in qb:
            pin.computeFrameJacobian(model, data, x, fid, LOCAL)

    def base_comp():
        for x in qb:
            J = pin.computeFrameJacobian(model, data, x, fid, LOCAL)
            (J * c) @ J.T

    def base_metric():
        out = np.empty(len(qb))
        for i, x in enumerate(qb):
            J = pin.computeFrameJacobian(model, data, x, fid, LOCAL)
            dX = ((J * c) @ J.T) @ F
            out[i] = np.sqrt(dX @ T_tol @ dX)
        return out

    def base_expected():
        out = np.empty(len(qb))
        for i, x in enumerate(qb):
            J = pin.computeFrameJacobian(model, data, x, fid, LOCAL)
            C = (J * c) @ J.T
            mu = C @ F
            out[i] = np.trace(T_tol @ C @ S @ C.T) + mu @ T_tol @ mu
        return out

    # warm up compiled kernels (compilation is cached on disk after the first run)
    robot.jacobian(q[:10], axes="tcp", check=False)
    batch.tolerance_metric(robot, q[:10], T_tol, F)
    robot.compliance(q[:10], axes="tcp", check=False)

    if args.single:
        bench_single(robot, model, data, fid, c, T_tol, F, T_flange_tcp)
        bench_two_step(robot, T_tol, F, rng, False)
        bench_first_call()
        return
    nb, nq = len(qb), len(q)
    print(f"stiffopt {stiffopt.__version__}, compiled kernels: {kin.use_compiled()}, "
          f"batch {nq}, baseline loop {nb} configurations")
    rows = [
        ("Jacobian (TCP, 6x7)", base_jac, lambda: robot.jacobian(q, axes="tcp", check=False)),
        ("compliance C_x = J C_q J^T", base_comp, lambda: robot.compliance(q, axes="tcp", check=False)),
        ("tolerance metric m (q -> m)", base_metric, lambda: batch.tolerance_metric(robot, q, T_tol, F)),
        ("expected value E[m^2] (C.25)", base_expected, lambda: batch.expected_tolerance(robot, q, T_tol, F, S)),
    ]
    for name, base, ours in rows:
        tb = best_time(base, 2) / nb * 1e6
        to = best_time(ours, 3) / nq * 1e6
        print(line(name, tb, to))
    # agreement with the baseline
    mb = base_metric()
    mo = batch.tolerance_metric(robot, qb, T_tol, F)
    print(f"max relative difference of m against the baseline: {np.max(np.abs(mo - mb) / mb):.2e}")
    flops = 7 * (9 + 27 + 6 + 6) + 7 * (9 + 36) + 7 * 12 + 6 * 14 + 2 * 36
    t_m = best_time(lambda: batch.tolerance_metric(robot, q, T_tol, F), 3) / nq
    print(f"tolerance metric: about {flops} flops/configuration -> {flops / t_m / 1e9:.2f} GFLOP/s "
          f"achieved ({t_m * 1e9:.0f} ns/configuration)")

    bench_single(robot, model, data, fid, c, T_tol, F, T_flange_tcp)
    bench_two_step(robot, T_tol, F, rng, args.million)
    bench_threads(robot, T_tol, F, rng)
    bench_first_call()

    if args.million:
        N = 1_000_000
        qm = robot.lower + (robot.upper - robot.lower) * rng.random((N, robot.n))
        tracemalloc.start()
        t = best_time(lambda: batch.tolerance_metric(robot, qm, T_tol, F), 1)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        tracemalloc.start()
        batch.expected_tolerance(robot, qm, T_tol, F, S)
        _, peak_e = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f"1,000,000 configurations: tolerance metric in {t:.2f} s; peak memory beyond the "
              f"{qm.nbytes / 1e6:.0f} MB input: {peak / 1e6:.1f} MB (m), {peak_e / 1e6:.1f} MB (E[m^2], "
              f"chunk {batch.DEFAULT_CHUNK}); unchunked C_x alone would be {N * 36 * 8 / 1e6:.0f} MB")


def _interleaved(a, b, reps=15, inner=300):
    """Best per-call time (s) of a and b, timed alternately (load on the machine hits both)."""
    a()
    b()
    ta = tb = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        for _ in range(inner):
            a()
        ta = min(ta, (time.perf_counter() - t) / inner)
        t = time.perf_counter()
        for _ in range(inner):
            b()
        tb = min(tb, (time.perf_counter() - t) / inner)
    return ta, tb


def bench_single(robot, model, data, fid, c, T_tol, F, T_flange_tcp) -> None:
    from stiffopt import metrics

    q = robot.display_q
    LWA, LOCAL = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, pin.ReferenceFrame.LOCAL

    def pin_c():
        J = pin.computeFrameJacobian(model, data, q, fid, LWA)
        return (J * c) @ J.T

    def pin_m():
        J = pin.computeFrameJacobian(model, data, q, fid, LOCAL)
        dX = ((J * c) @ J.T) @ F
        return np.sqrt(dX @ T_tol @ dX)

    def pin_d():
        J = pin.computeFrameJacobian(model, data, q, fid, LWA)
        return ((J * c) @ J.T) @ F

    def pin_fk():
        pin.framesForwardKinematics(model, data, q)
        return data.oMf[fid].homogeneous

    def pin_j():
        return pin.computeFrameJacobian(model, data, q, fid, LWA)

    print("single configuration through the public API vs the Pinocchio per-configuration loop (goal <= 1.5x):")
    rows = [("robot.compliance(q)", pin_c, lambda: robot.compliance(q)),
            ("metrics.tolerance(robot.compliance(q, axes='tcp'), T, F)", pin_m,
             lambda: metrics.tolerance(robot.compliance(q, axes="tcp"), T_tol, F)),
            ("robot.deflection(q, F)", pin_d, lambda: robot.deflection(q, F)),
            ("robot.fk(q)  (peer: framesForwardKinematics + oMf)", pin_fk, lambda: robot.fk(q)),
            ("robot.jacobian(q)  (peer: computeFrameJacobian)", pin_j, lambda: robot.jacobian(q))]
    for name, base, ours in rows:
        tb, to = _interleaved(base, ours)
        print(f"  {name:<58s} Pinocchio {tb * 1e6:6.2f} us   stiffopt {to * 1e6:6.2f} us   ratio {to / tb:5.2f}x")


def bench_first_call() -> None:
    """A fresh process: import, load the robot, one compliance call (what a user's script pays
    first), compiled kernels (from the disk cache) against the numpy path, same run."""
    import subprocess
    import sys

    ours = ("import time; t = time.perf_counter(); import numpy as np, stiffopt; "
            "r = stiffopt.load_robot('iiwa14'); t1 = time.perf_counter(); r.compliance(r.display_q); "
            "print(time.perf_counter() - t, time.perf_counter() - t1)")

    def run(code, env=None):
        best = (float("inf"), 0.0)
        for _ in range(3):
            out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
            a, b = map(float, out.stdout.split()[-2:])
            best = min(best, (a, b))
        return best

    import os

    tot, call = run(ours)
    env = dict(os.environ, STIFFOPT_NO_NUMBA="1")
    tot_np, call_np = run(ours, env)
    print(f"first call in a fresh process (import + load_robot + robot.compliance(q)): compiled {tot:.2f} s "
          f"(the call {call:.2f} s: numba start-up and loading the cached kernel), numpy path {tot_np:.2f} s "
          f"(the call {call_np * 1e3:.1f} ms)")


def _peak(fn):
    tracemalloc.start()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak


def bench_two_step(robot, T_tol, F, rng, million: bool) -> None:
    from stiffopt import metrics

    print("public two-step path (robot.compliance, then metrics.tolerance) vs the fused batch.tolerance_metric "
          "(goal <= 2x, time and peak memory beyond the input):")
    sizes = [1, 10, 1000, 100_000] + ([1_000_000] if million else [])
    for N in sizes:
        q = robot.lower + (robot.upper - robot.lower) * rng.random((N, robot.n))

        def two():
            return metrics.tolerance(robot.compliance(q, axes="tcp", check=False), T_tol, F)

        def fused():
            return batch.tolerance_metric(robot, q, T_tol, F)

        np.testing.assert_allclose(two(), fused(), rtol=1e-12)
        if N <= 1000:
            tf, tt = _interleaved(fused, two, reps=9, inner=max(1, 3000 // N))
        else:
            tf, tt = best_time(fused, 3), best_time(two, 3)
        mf, mt = _peak(fused), _peak(two)
        print(f"  N {N:>9,d}: fused {tf / N * 1e6:9.4f} us/cfg {mf / 1e6:8.2f} MB   two-step {tt / N * 1e6:9.4f} us/cfg "
              f"{mt / 1e6:8.2f} MB   time ratio {tt / tf:5.2f}x   memory ratio {mt / max(mf, 1):6.1f}x")


def bench_threads(robot, T_tol, F, rng) -> None:
    import os

    from stiffopt import _kernels

    N = 400_000
    q = robot.lower + (robot.upper - robot.lower) * rng.random((N, robot.n))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if "threads" not in getattr(_kernels.tolerance_metric, "__code__").co_varnames:  # older checkouts
        t1 = best_time(lambda: batch.tolerance_metric(robot, q, T_tol, F), 5)
        print(f"batched q -> m, {N:,d} configurations: one core {t1 / N * 1e6:.4f} us/cfg (goal <= 0.12); "
              "no every-core option")
        return
    t1 = best_time(lambda: _kernels.tolerance_metric(robot.chain, robot.joint_compliance, q, T_tol, F, threads=1), 5)
    ta = best_time(lambda: _kernels.tolerance_metric(robot.chain, robot.joint_compliance, q, T_tol, F, threads=0), 5)
    print(f"batched q -> m, {N:,d} configurations: one core {t1 / N * 1e6:.4f} us/cfg (goal <= 0.12); "
          f"every core ({cores}, threads=0) {ta / N * 1e6:.4f} us/cfg, speed-up {t1 / ta:.2f}x")


if __name__ == "__main__":
    main()
