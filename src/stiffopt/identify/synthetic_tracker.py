"""Synthetic laser-tracker measurements with a known compliance (input of :mod:`stiffopt.identify.cartesian`).

Each measurement: a configuration ``q`` drawn uniformly inside the joint limits (minus ``margin``),
a force of random direction (uniform on the sphere) and magnitude (uniform in ``force``, N) plus
optionally a moment (uniform direction, magnitude in ``moment``, N m) applied at the measured point
P (base axes); the true displacement of P is the robot's stiffness model (``Robot.deflection`` with
the TCP at P: ``J C_q J^T F``, eq. 2.4/2.5) plus, when given, a tool compliance ``C_t`` at P in tip
axes (``H C_t H^T F``, A.38). The measured displacement adds white Gaussian noise (``noise``, m, per
axis) and, when ``rotation_noise`` is given, the rotation is measured too (rad, per axis).
``outliers`` measurements get an extra gross error of ``outlier_size`` (m) in a random direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..screw import frame_change
from .tracker_data import TrackerMeasurements, tool_point, write_measurements

__all__ = ["SyntheticMeasurements", "synthetic_measurements", "random_configurations"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SyntheticMeasurements:
    """Generated measurements and their ground truth.

    Attributes:
        measurements: the noisy measurements.
        true_compliance: (n,) joint compliances used, rad/(N m).
        true_tool_compliance: (6, 6) tool compliance at P in tip axes, or None.
        displacement_true, rotation_true: (m, 3) noise-free values, m and rad (base axes).
        T_tip_point: (4, 4) the measured point in the tip frame.
        outliers: 0-based indices of the measurements with a gross error.
        noise, rotation_noise: the noise levels, m and rad (None: rotations not measured).
    """

    measurements: TrackerMeasurements
    true_compliance: Array
    true_tool_compliance: Array | None
    displacement_true: Array
    rotation_true: Array
    T_tip_point: Array
    outliers: tuple[int, ...]
    noise: float
    rotation_noise: float | None

    def write_csv(self, path) -> None:
        """Write the measurements in the ``identify-cartesian`` input format."""
        write_measurements(path, self.measurements)


def random_configurations(robot, count: int, rng: np.random.Generator, margin: float = 0.1) -> Array:
    """(count, n) configurations uniform inside ``[lower + margin, upper - margin]`` (rad);
    unlimited joints in [-pi, pi]."""
    lo = np.where(np.isfinite(robot.lower), robot.lower + margin, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper - margin, np.pi)
    if np.any(hi <= lo):
        j = int(np.argmax(hi <= lo))
        raise InputError(f"margin = {margin} rad leaves no range for joint {robot.joint_names[j]} "
                         f"[{robot.lower[j]:.4g}, {robot.upper[j]:.4g}]")
    return rng.uniform(lo, hi, size=(count, robot.n))


def _unit(rng: np.random.Generator, m: int) -> Array:
    v = rng.normal(size=(m, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def synthetic_measurements(
    robot,
    n: int = 40,
    *,
    point: ArrayLike | None = None,
    compliance: ArrayLike | None = None,
    tool_compliance: ArrayLike | None = None,
    noise: float = 5e-6,
    rotation_noise: float | None = None,
    force: tuple[float, float] = (50.0, 200.0),
    moment: tuple[float, float] | None = None,
    q: ArrayLike | None = None,
    wrench: ArrayLike | None = None,
    margin: float = 0.1,
    outliers: int = 0,
    outlier_size: float = 100e-6,
    seed: int = 0,
) -> SyntheticMeasurements:
    """Generate tracker measurements with known joint (and tool) compliances.

    Args:
        robot: the robot; its stiffness model and kinematics make the truth.
        n: number of measurements (ignored when ``q`` is given).
        point: measured point P in the tip frame, (3,) m; default the robot's TCP.
        compliance: (n,) true joint compliances, rad/(N m); default ``robot.joint_compliance``.
        tool_compliance: (6, 6) true tool compliance at P, tip axes (symmetric PSD), or None.
        noise: displacement noise standard deviation per axis, m (tracker: ~5e-6).
        rotation_noise: rotation noise per axis, rad; None: rotations are not measured.
        force: (min, max) force magnitude, N; moment: (min, max) moment magnitude, N m, or None.
        q, wrench: a given design (m, n) rad and (m, 6) N, N m (e.g. from ``design-measurements``).
        margin: distance from the joint limits of the random configurations, rad.
        outliers: how many measurements get a gross error of ``outlier_size`` m.
        seed: random seed (equal seeds, equal data).
    """
    rng = np.random.default_rng(seed)
    if point is None:
        T_pt = robot.T_tip_tcp
    else:
        T_pt = tool_point(point)
    if not (np.isfinite(noise) and noise >= 0):
        raise InputError(f"noise must be >= 0 m, got {noise!r}")
    if rotation_noise is not None and not (np.isfinite(rotation_noise) and rotation_noise >= 0):
        raise InputError(f"rotation_noise must be >= 0 rad, got {rotation_noise!r}")
    if q is None:
        if n < 1:
            raise InputError(f"n must be >= 1 measurement, got {n}")
        qs = random_configurations(robot, n, rng, margin)
    else:
        qs = robot.check_q(np.atleast_2d(np.asarray(q, float)), name="q")
    m = qs.shape[0]
    if wrench is None:
        if not 0 <= force[0] <= force[1]:
            raise InputError(f"force must be (min, max) with 0 <= min <= max N, got {force}")
        F = np.zeros((m, 6))
        F[:, :3] = _unit(rng, m) * rng.uniform(*force, size=(m, 1))
        if moment is not None:
            F[:, 3:] = _unit(rng, m) * rng.uniform(*moment, size=(m, 1))
    else:
        F = np.atleast_2d(np.asarray(wrench, float))
        if F.shape != (m, 6):
            raise ShapeError(f"wrench must have shape ({m}, 6), got {F.shape}")
    c = robot.joint_compliance if compliance is None else np.asarray(compliance, float)
    r = robot.with_tool(T_pt).with_joint_compliance(c)
    dX = r.deflection(qs, F, check=False)
    Ct = None
    if tool_compliance is not None:
        Ct = np.asarray(tool_compliance, float)
        if Ct.shape != (6, 6) or not np.allclose(Ct, Ct.T):
            raise InputError("tool_compliance must be a symmetric (6, 6) matrix at the point, tip axes")
        R = (r.fk(qs, check=False) @ np.linalg.inv(T_pt))[:, :3, :3]
        H = frame_change(R)  # tip axes -> base axes, diag(R, R) (eq. A.17)
        dX = dX + np.einsum("mab,bc,mdc,md->ma", H, Ct, H, F)
    d = dX[:, :3] + rng.normal(0.0, noise, size=(m, 3)) if noise > 0 else dX[:, :3].copy()
    bad: tuple[int, ...] = ()
    if outliers:
        if not 0 < outliers <= m:
            raise InputError(f"outliers must be in 0..{m}, got {outliers}")
        bad = tuple(sorted(int(i) for i in rng.choice(m, size=outliers, replace=False)))
        d[list(bad)] += _unit(rng, outliers) * outlier_size
    rot = None
    if rotation_noise is not None:
        rot = dX[:, 3:] + rng.normal(0.0, rotation_noise, size=(m, 3))
    meas = TrackerMeasurements.from_arrays(qs, F, d, rot, source="synthetic")
    return SyntheticMeasurements(meas, np.asarray(c, float).copy(), Ct, dX[:, :3].copy(), dX[:, 3:].copy(),
                                 np.asarray(T_pt, float), bad, float(noise), rotation_noise)
