"""An independent laser-tracker data generator for identification tests (not stiffopt's
``synthetic_tracker``): Pinocchio directly on the upstream-generated URDF of the ROS-Industrial
KUKA KR 16-2 (stiffopt reads the xacro), the *exact* (non-linear) static equilibrium of the
joint springs under a wrench fixed in base axes, a tool spring in series (tip axes, at the
measured point) composed on the deflected pose by the SE(3) exponential, the displacement and
rotation of the measured point from the two poses (log map), white tracker noise, optional
noise on the *reported* loads (a load cell) and gross outliers.

Conventions: wrench [Fx Fy Fz Mx My Mz] at the measured point P, base axes, N and N m;
displacement [dx dy dz] m and rotation [drx dry drz] rad of P, base axes; P fixed in the
flange frame at ``point`` m (tip axes).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

KR16_URDF = Path(__file__).parent / "data" / "kuka_kr16_support" / "urdf" / "kr16_2.urdf"
KR16_XACRO = KR16_URDF.with_name("kr16_2.xacro")
# plausible KR 16-2 joint compliances, rad/(N m) (A1..A6), and a diagonal tool compliance at P,
# tip axes (m/N x3, rad/(N m) x3)
KR16_COMPLIANCE = np.array([1.5e-6, 0.9e-6, 1.6e-6, 4.5e-6, 5.0e-6, 7.0e-6])
KR16_TOOL = np.array([2e-8, 3e-8, 1e-8, 4e-7, 3e-7, 5e-7])


@dataclass
class OracleData:
    q: np.ndarray          # (m, n) rad, as reported
    wrench: np.ndarray     # (m, 6) as reported (load-cell noise included)
    displacement: np.ndarray  # (m, 3) m, measured
    rotation: np.ndarray   # (m, 3) rad, measured
    outliers: tuple[int, ...]


class Oracle:
    def __init__(self, urdf: Path = KR16_URDF, tip: str = "link_6", flange=(0.158, 0.0, 0.0)):
        """``tip``: the URDF link the flange is fixed to, ``flange``: the flange origin in it (m, same
        axes; the upstream URDF has no ``flange`` link: it is link_6 moved 0.158 m along x)."""
        self.flange = np.asarray(flange, float)
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()
        self.fid = self.model.getFrameId(tip)
        self.n = self.model.nq
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()

    def _pose_and_jacobian(self, q: np.ndarray, p: np.ndarray):
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        oMf = d.oMf[self.fid].copy()
        p = p + self.flange
        Jf = pin.getFrameJacobian(m, d, self.fid, pin.LOCAL_WORLD_ALIGNED)  # flange origin, world axes
        r = oMf.rotation @ p
        Jp = Jf.copy()
        Jp[:3] = Jf[:3] - pin.skew(r) @ Jf[3:]  # v_P = v_F + w x r
        return oMf, Jp

    def point_pose(self, q: np.ndarray, p: np.ndarray) -> pin.SE3:
        oMf, _ = self._pose_and_jacobian(q, p)
        return oMf * pin.SE3(np.eye(3), p + self.flange)

    def deflect(self, q: np.ndarray, F: np.ndarray, c: np.ndarray, p: np.ndarray,
                tool: np.ndarray | None = None, iterations: int = 8) -> np.ndarray:
        """Exact displacement and rotation (6,) of P (base axes) under F (base axes, at P)."""
        T0 = self.point_pose(q, p)
        dq = np.zeros(self.n)
        for _ in range(iterations):  # equilibrium dq = C J(q + dq)^T F (the load follows the point)
            _, J = self._pose_and_jacobian(q + dq, p)
            dq = c * (J.T @ F)
        T1 = self.point_pose(q + dq, p)
        if tool is not None:
            R = T1.rotation  # tip axes = point axes
            G = np.concatenate([R.T @ F[:3], R.T @ F[3:]])
            T1 = T1 * pin.exp6(pin.Motion(tool * G))
        return np.concatenate([T1.translation - T0.translation, pin.log3(T1.rotation @ T0.rotation.T)])

    def generate(self, m: int, seed: int, *, point=(0.05, 0.02, 0.20), compliance=KR16_COMPLIANCE,
                 tool=None, force=(50.0, 200.0), moment=(5.0, 20.0), noise=7e-6, rotation_noise=20e-6,
                 load_noise=(0.0, 0.0), outliers=0, outlier_size=150e-6, margin=0.2) -> OracleData:
        """m measurements; ``load_noise`` = (N, N m) standard deviation of the reported loads."""
        rng = np.random.default_rng(seed)
        p = np.asarray(point, float)
        lo = np.maximum(self.lower, -np.pi) + margin
        hi = np.minimum(self.upper, np.pi) - margin
        q = rng.uniform(lo, hi, size=(m, self.n))
        u = rng.normal(size=(m, 3))
        v = rng.normal(size=(m, 3))
        F = np.zeros((m, 6))
        F[:, :3] = u / np.linalg.norm(u, axis=1, keepdims=True) * rng.uniform(*force, size=(m, 1))
        if moment is not None:
            F[:, 3:] = v / np.linalg.norm(v, axis=1, keepdims=True) * rng.uniform(*moment, size=(m, 1))
        dX = np.array([self.deflect(q[i], F[i], np.asarray(compliance, float), p, tool) for i in range(m)])
        d = dX[:, :3] + rng.normal(0, noise, (m, 3))
        rot = dX[:, 3:] + rng.normal(0, rotation_noise, (m, 3))
        bad: tuple[int, ...] = ()
        if outliers:
            bad = tuple(sorted(rng.choice(m, outliers, replace=False).tolist()))
            w = rng.normal(size=(outliers, 3))
            d[list(bad)] += w / np.linalg.norm(w, axis=1, keepdims=True) * outlier_size
        Fr = F.copy()
        Fr[:, :3] += rng.normal(0, load_noise[0], (m, 3))
        Fr[:, 3:] += rng.normal(0, load_noise[1], (m, 3))
        return OracleData(q, Fr, d, rot, bad)
