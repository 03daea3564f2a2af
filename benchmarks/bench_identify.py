"""Benchmark of the identification (issue 13): tracker identification of 1,000 measurements and the
joint-log identification with its noise correction.

Run: ``python benchmarks/bench_identify.py [--m 1000] [--quick]``.

Tracker identification, iiwa14, measured point (0.1, 0.05, 0.15) m in the flange frame, m
measurements of 50-200 N forces with 5 um noise (``stiffopt.identify.synthetic_tracker``):

* stiffopt: ``identify_cartesian`` end to end (batched design matrix, SVD weighted least squares,
  standard errors and intervals, per-measurement deletion outlier test, identifiability report),
  and its core alone (``design_matrix`` + ``wls_fit``).
* peers, timed in the same run on the same data: the problem built naively, one Pinocchio
  ``computeFrameJacobian`` (LOCAL_WORLD_ALIGNED, at a frame added at the measured point) per
  measurement and rows ``J[:3] * (J^T F)``, then solved by ``numpy.linalg.lstsq`` and by
  ``scipy.optimize.least_squares`` (trf, ``x_scale="jac"``) on the residual function. The
  estimates are printed against each other (relative difference).

Joint log (thesis section 5.4): ``identify`` on a 7-joint synthetic log with and without the
noise-corrected estimate (SIMEX), to show what the correction costs.

BLAS runs single-threaded for every contender (``OPENBLAS_NUM_THREADS=1``, set before numpy is
imported): on small matrices its threads only contend, and on a loaded machine a 3000 x 7 QR then
takes 70 ms instead of 1 ms.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time, line  # noqa: E402

import stiffopt  # noqa: E402
from stiffopt.identify.joint_logs import identify  # noqa: E402
from stiffopt.identify.cartesian import design_matrix, identify_cartesian, tool_point, wls_fit  # noqa: E402
from stiffopt.identify.synthetic_log import synthetic_log  # noqa: E402
from stiffopt.identify.synthetic_tracker import synthetic_measurements  # noqa: E402


def pinocchio_rows(robot, T_tip_point, q, F):
    """The naive build: one Pinocchio Jacobian per measurement, rows J[:3] * (J^T F)."""
    import pinocchio as pin

    model = robot.model.copy() if hasattr(robot.model, "copy") else robot.model
    fid_tip = model.getFrameId(robot.tip)
    ftip = model.frames[fid_tip]
    placement = ftip.placement * pin.SE3(T_tip_point[:3, :3].copy(), T_tip_point[:3, 3].copy())
    fid = model.addFrame(pin.Frame("measured_point", ftip.parentJoint, fid_tip, placement, pin.FrameType.OP_FRAME))
    data = model.createData()
    rows = []
    for qi, Fi in zip(q, F):
        J = pin.computeFrameJacobian(model, data, robot.q_to_pinocchio(qi), fid, pin.LOCAL_WORLD_ALIGNED)
        tau = J.T @ Fi
        rows.append(J[:3] * tau[None, :])
    return np.vstack(rows)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--m", type=int, default=1000, help="tracker measurements")
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args()
    rep = 1 if args.quick else 3
    robot = stiffopt.load_robot("iiwa14")
    T = tool_point((0.1, 0.05, 0.15))
    s = synthetic_measurements(robot, args.m, point=T[:3, 3], seed=0)
    meas = s.measurements
    y = meas.displacement.reshape(-1)
    m = args.m
    print(f"tracker identification, iiwa14, {m} measurements (3 rows each), 7 joint compliances; per measurement")

    res = identify_cartesian(robot, meas, T_tip_point=T)  # warm (kernels compiled)
    t_full = best_time(lambda: identify_cartesian(robot, meas, T_tip_point=T), rep)

    def core():
        A = design_matrix(robot, meas.q, meas.wrench, T_tip_point=T).reshape(-1, robot.n)
        return wls_fit(A, y)

    core()
    t_core = best_time(core, rep)

    def peer_lstsq():
        A = pinocchio_rows(robot, T, meas.q, meas.wrench)
        return np.linalg.lstsq(A, y, rcond=None)[0]

    def peer_scipy():
        from scipy.optimize import least_squares

        A = pinocchio_rows(robot, T, meas.q, meas.wrench)
        return least_squares(lambda c: A @ c - y, x0=robot.joint_compliance * 0.5, jac=lambda c: A,
                             method="trf", x_scale="jac").x

    c_lstsq = peer_lstsq()
    t_lstsq = best_time(peer_lstsq, rep)
    c_scipy = peer_scipy()
    t_scipy = best_time(peer_scipy, rep)
    t_build = best_time(lambda: pinocchio_rows(robot, T, meas.q, meas.wrench), rep)
    us = 1e6 / m
    print(line("core vs Pinocchio loop + lstsq", t_lstsq * us, t_core * us))
    print(line("core vs Pinocchio loop + scipy lsq", t_scipy * us, t_core * us))
    print(line("full report vs Pinocchio + lstsq", t_lstsq * us, t_full * us,
               "stiffopt also: SE, CI, outliers, identifiability"))
    print(line("design matrix vs Pinocchio loop", t_build * us,
               best_time(lambda: design_matrix(robot, meas.q, meas.wrench, T_tip_point=T), rep) * us))
    d1 = float(np.max(np.abs(res.compliance / c_lstsq - 1)))
    d2 = float(np.max(np.abs(res.compliance / c_scipy - 1)))
    err = float(np.max(np.abs(res.compliance / s.true_compliance - 1)))
    print(f"estimates: stiffopt vs lstsq max rel diff {d1:.2e}, vs scipy {d2:.2e}; vs truth {err:.2%} "
          f"(total times: stiffopt full {t_full * 1e3:.1f} ms, core {t_core * 1e3:.1f} ms, lstsq peer "
          f"{t_lstsq * 1e3:.1f} ms, scipy peer {t_scipy * 1e3:.1f} ms)")

    log = synthetic_log(seed=0).to_load_log()
    identify(log, robot)
    t_thesis = best_time(lambda: identify(log, robot, noise_correction=False), rep)
    t_nc = best_time(lambda: identify(log, robot), rep)
    print(f"joint log ({log.time.size} samples x 7 joints): thesis estimate {t_thesis * 1e3:.0f} ms, with the "
          f"noise-corrected estimate {t_nc * 1e3:.0f} ms (x{t_nc / t_thesis:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
