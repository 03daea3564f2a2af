"""Gravity torque and sag per configuration (issue 24) against a Pinocchio loop in the same run.

Stages, on example-robot-data's UR10 with a 2 kg payload (the bundled iiwa14 when example-robot-data
is missing), per configuration:

* gravity torque ``g(q)``: ``Robot.gravity_torque(Q)`` (one compiled pass over the batch) against a
  Python loop of ``pin.computeGeneralizedGravity`` on the model with the payload appended;
* gravity sag ``dX_g = J C_q (-g)``: ``Robot.gravity_deflection(Q)`` (torque and sag fused, J never
  formed) against the loop of ``computeGeneralizedGravity`` + ``computeFrameJacobian`` (TCP frame,
  LOCAL_WORLD_ALIGNED) + ``J @ (c * -g)`` in numpy;
* one configuration (``Robot.gravity_deflection(q)``, checked) against one such Pinocchio call;
* the compensation with its equilibrium check (``gravity.compensate``) for one configuration.

Every figure comes with the load average of the machine (the machine is shared); the ratios are
what to compare. Run: ``python benchmarks/bench_gravity.py [--n 100000] [--quick]``
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time, line  # noqa: E402

import pinocchio as pin  # noqa: E402

import stiffopt  # noqa: E402
from stiffopt import kinematics as kin  # noqa: E402
from stiffopt.gravity import Payload, compensate  # noqa: E402


def _robot():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            r = stiffopt.load_robot("ur10", geometry=False,
                                    joint_compliance=[1.2e-5, 1.0e-5, 2.0e-5, 4.0e-5, 4.0e-5, 5.0e-5])
        except stiffopt.StiffoptError:
            r = stiffopt.load_robot("iiwa14", geometry=False)
    T = np.eye(4)
    T[2, 3] = 0.15
    return r.with_tool(T).with_payload(Payload(mass=2.0, com=(0.0, 0.0, 0.05)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000, help="configurations per timed batch")
    ap.add_argument("--quick", action="store_true", help="10x fewer configurations")
    args, _ = ap.parse_known_args()  # run_all.py passes its own options to every benchmark
    n = args.n // (10 if args.quick else 1)
    r = _robot()
    m = r.model.copy()
    fid = m.getFrameId(r.tip, pin.FrameType.BODY)
    T_joint_tcp = m.frames[fid].placement.homogeneous @ r.T_tip_tcp
    m.appendBodyToJoint(m.njoints - 1, pin.Inertia(2.0, np.array([0.0, 0.0, 0.05]), np.zeros((3, 3))), pin.SE3(T_joint_tcp))
    m.addFrame(pin.Frame("tcp", m.njoints - 1, fid, pin.SE3(T_joint_tcp), pin.FrameType.OP_FRAME))
    tcp = m.getFrameId("tcp")
    m.gravity.linear = r.T_world_base[:3, :3] @ r.gravity
    d = m.createData()
    rng = np.random.default_rng(0)
    Q = rng.uniform(np.maximum(r.lower, -np.pi), np.minimum(r.upper, np.pi), (n, r.n))
    npin = min(n, 5000)
    c = r.joint_compliance

    def pin_tau():
        for q in Q[:npin]:
            pin.computeGeneralizedGravity(m, d, q)

    def pin_sag():
        for q in Q[:npin]:
            g = pin.computeGeneralizedGravity(m, d, q)
            J = pin.computeFrameJacobian(m, d, q, tcp, pin.LOCAL_WORLD_ALIGNED)
            J @ (c * -g)

    r.gravity_deflection(Q[:10])  # compile (or load the disk cache) before timing
    r.gravity_torque(Q[:10])
    r.gravity_deflection(Q[0])
    load = os.getloadavg()[0]
    print(f"stiffopt {stiffopt.__version__}, compiled kernels: {kin.use_compiled()}, {r.name} + 2 kg payload, "
          f"{n} configurations (Pinocchio loop: {npin}); load average {load:.2f} (2 cores shared: compare ratios)")
    tp = best_time(pin_tau, 3) / npin * 1e6
    to = best_time(lambda: r.gravity_torque(Q, check=False), 3) / n * 1e6
    print(line("gravity torque g(q), batched", tp, to, "baseline: pin.computeGeneralizedGravity loop"))
    tp = best_time(pin_sag, 3) / npin * 1e6
    to = best_time(lambda: r.gravity_deflection(Q, check=False), 3) / n * 1e6
    print(line("gravity sag J C_q (-g), batched", tp, to, "baseline: g + computeFrameJacobian + J @ (c g)"))
    q0 = Q[0]
    reps = 2000

    def pin_one():
        for _ in range(reps):
            g = pin.computeGeneralizedGravity(m, d, q0)
            pin.computeFrameJacobian(m, d, q0, tcp, pin.LOCAL_WORLD_ALIGNED) @ (c * -g)

    def ours_one():
        for _ in range(reps):
            r.gravity_deflection(q0)

    tp = best_time(pin_one, 3) / reps * 1e6
    to = best_time(ours_one, 3) / reps * 1e6
    print(line("gravity sag, one configuration", tp, to, "ours checks q (shape, finite, limits)"))
    F = np.array([0.0, 0.0, -50.0, 0.0, 0.0, 0.0])
    tc = best_time(lambda: compensate(r, q0, F), 3) * 1e6
    print(f"{'compensate (one q, with equilibria)':<34s} {tc:9.1f} us per configuration (two solved equilibria "
          f"and the first-order prediction); load average {os.getloadavg()[0]:.2f}")
    ref = np.array([pin.computeGeneralizedGravity(m, d, q) for q in Q[:200]])
    err = np.abs(r.gravity_torque(Q[:200]) - ref).max() / np.abs(ref).max()
    print(f"max |stiffopt - Pinocchio| / max |g| over 200 configurations: {err:.1e}")


if __name__ == "__main__":
    main()
