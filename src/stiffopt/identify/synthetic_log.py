"""Synthetic joint-loading logs with a known loading compliance (thesis section 5, figures 5.1-5.3).

Each joint is a PI(D) position controller holding a constant commanded position, acting on a link
of inertia ``J`` under an external (hand-applied) torque ``tau(t)``::

    J e'' = tau - Kp e - Kd e' - Ki integral(e),    e = q_msr - q_cmd   (rad)

with ``Kp = 1 / c_p``: ``c_p`` (rad/(N m)) is the *proportional compliance*, the slope of the
error under load in the limit where neither the inertia nor the integral action has had time to
act. Both effects make the effective compliance smaller (thesis section 5.3). The integral term
winds up during a load and makes the error overshoot past zero after release (figure 5.1) and the
load/unload curve a hysteresis loop (figure 5.3); the error then decays back to zero during the
rest period.

The *true loading compliance* returned with the log is section 5.4's quantity evaluated on the
ground truth: the ``fraction`` (90 %) quantile of ``e / tau`` over the samples of the exact loading
phases (each load's rise from rest to its peak) with ``|tau|`` at least ``point_fraction`` (20 %)
of the load's peak, computed from the noise-free error and the offset-free torque. It is a few per
cent below ``c_p`` (about 0.94 ``c_p`` with the default dynamics) and is what the identification
has to recover from the noisy, offset log.

Loads are smooth pulses (raised-cosine rise to a random peak, quick raised-cosine release) of
random amplitude, direction (per joint) and duration, separated by rest periods. The logged
torque has a constant offset (the gravity load at rest, which the identification removes by
taking the first samples as zero) and white sensor noise; the logged positions have encoder
noise. The dynamics are integrated exactly for piecewise-linear input (first-order hold).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm
from scipy.signal import lfilter, ss2tf

from ..errors import InputError, ShapeError
from .joint_logs import LoadLog, write_log
from .noise import loading_compliance

__all__ = ["JointController", "SyntheticLog", "Pulse", "synthetic_log", "THESIS_COMPLIANCE",
           "IIWA14_TORQUE_LIMIT"]

Array = NDArray[np.float64]

#: Table 5.1 loading compliances of the iiwa14, rad/(N m), joints 1..7.
THESIS_COMPLIANCE = np.array([80e-6, 78e-6, 100e-6, 160e-6, 190e-6, 280e-6, 240e-6])
#: iiwa14 joint torque limits (URDF/datasheet), N m, joints 1..7.
IIWA14_TORQUE_LIMIT = np.array([320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0])


@dataclass(frozen=True)
class JointController:
    """One joint: loading compliance and the controller/inertia dynamics around it.

    Attributes:
        compliance: loading compliance ``c = 1 / Kp``, rad/(N m).
        natural_frequency: ``sqrt(Kp / J) / (2 pi)``, Hz (sets the inertia ``J``).
        damping_ratio: ``Kd / (2 sqrt(Kp J))``.
        integral_time: ``Ti = Kp / Ki``, s (wind-up and overshoot grow as it shrinks; ``inf``:
            pure proportional control, no overshoot).
    """

    compliance: float
    natural_frequency: float = 25.0
    damping_ratio: float = 0.8
    integral_time: float = 3.0

    @property
    def kp(self) -> float:
        """Proportional gain, N m/rad."""
        return 1.0 / self.compliance

    @property
    def inertia(self) -> float:
        """Link inertia about the joint axis, kg m^2."""
        return self.kp / (2 * np.pi * self.natural_frequency) ** 2

    @property
    def kd(self) -> float:
        """Derivative gain, N m s/rad."""
        return 2.0 * self.damping_ratio * np.sqrt(self.kp * self.inertia)

    @property
    def ki(self) -> float:
        """Integral gain, N m/(rad s)."""
        return self.kp / self.integral_time

    def state_matrices(self) -> tuple[Array, Array]:
        """Continuous state space ``x' = A x + B tau`` with ``x = [integral(e), e, e']``."""
        J = self.inertia
        A = np.array([[0.0, 1.0, 0.0],
                      [0.0, 0.0, 1.0],
                      [-self.ki / J, -self.kp / J, -self.kd / J]])
        B = np.array([0.0, 0.0, 1.0 / J])
        return A, B


@dataclass(frozen=True)
class Pulse:
    """One hand-applied load: start time, rise and release durations (s), peak torques (n,) N m."""

    start: float
    rise: float
    release: float
    peak: Array

    @property
    def end(self) -> float:
        return self.start + self.rise + self.release


@dataclass(frozen=True)
class SyntheticLog:
    """A generated log and its ground truth.

    Attributes:
        time: (N,) s.
        q_cmd, q_msr: (N, n) commanded and measured joint positions, rad.
        tau_ext: (N, n) logged external torque including offset and noise, N m.
        true_compliance: (n,) true loading compliance per joint (see the module docstring),
            rad/(N m).
        proportional_compliance: (n,) ``1 / Kp`` per joint, rad/(N m).
        tau_true: (N, n) applied torque without offset and noise, N m.
        error_true: (N, n) position error without noise, rad.
        torque_offset: (n,) constant offset added to the logged torque, N m.
        pulses: the applied loads, in time order.
        joints: the joint models.
    """

    time: Array
    q_cmd: Array
    q_msr: Array
    tau_ext: Array
    true_compliance: Array
    proportional_compliance: Array
    tau_true: Array
    error_true: Array
    torque_offset: Array
    pulses: tuple[Pulse, ...]
    joints: tuple[JointController, ...]
    columns: dict = field(default_factory=dict, repr=False)

    @property
    def n(self) -> int:
        return self.q_cmd.shape[1]

    def to_load_log(self):
        """The log as a :class:`stiffopt.identify.joint_logs.LoadLog`."""
        return LoadLog.from_arrays(self.time, self.q_cmd, self.q_msr, self.tau_ext, source="synthetic")

    def write_csv(self, path) -> None:
        """Write the log in the identification input format (``time, q_cmd_j, q_msr_j, tau_ext_j``)."""
        write_log(path, self.to_load_log())


def _pulse_shape(t: Array, p: Pulse) -> Array:
    """Unit load profile of a pulse at times t: raised-cosine rise to 1, raised-cosine release."""
    s = np.zeros_like(t)
    r = (t >= p.start) & (t < p.start + p.rise)
    s[r] = 0.5 - 0.5 * np.cos(np.pi * (t[r] - p.start) / p.rise)
    f = (t >= p.start + p.rise) & (t < p.end)
    s[f] = 0.5 + 0.5 * np.cos(np.pi * (t[f] - p.start - p.rise) / p.release)
    return s


def _simulate(joint: JointController, time: Array, tau: Array) -> Array:
    """Position error e(t) (N,) for torque tau(t) (N,), exact for piecewise-linear tau."""
    A, B = joint.state_matrices()
    dt = float(time[1] - time[0])
    # first-order hold: augmented matrix exponential [[A, B, 0], [0, 0, 1/dt], [0, 0, 0]]
    M = np.zeros((5, 5))
    M[:3, :3] = A * dt
    M[:3, 3] = B * dt
    M[3, 4] = 1.0
    E = expm(M)
    Phi, G1, G2 = E[:3, :3], E[:3, 3], E[:3, 4]
    # x_{k+1} = Phi x_k + (G1 - G2) tau_k + G2 tau_{k+1}; with w_k = x_k - G2 tau_k this is the
    # ordinary discrete system w_{k+1} = Phi w_k + (Phi G2 + G1 - G2) tau_k, e_k = w_k[1] + G2[1] tau_k,
    # applied as a linear filter (x_0 = 0, tau_0 = 0: at rest).
    Bw = Phi @ G2 + G1 - G2
    C = np.array([[0.0, 1.0, 0.0]])
    num, den = ss2tf(Phi, Bw[:, None], C, np.array([[G2[1]]]))
    return lfilter(num[0], den, tau)


def synthetic_log(
    compliance: ArrayLike = THESIS_COMPLIANCE,
    *,
    fraction: float = 0.9,
    point_fraction: float = 0.2,
    torque_limit: ArrayLike | None = None,
    n_pulses: int = 16,
    rate: float = 200.0,
    rest_start: float = 2.0,
    rest: tuple[float, float] = (7.0, 9.0),
    rise: tuple[float, float] = (0.4, 1.2),
    release: tuple[float, float] = (0.1, 0.3),
    amplitude: tuple[float, float] = (0.25, 0.6),
    load_probability: float = 1.0,
    torque_noise: float = 0.003,
    position_noise: float = 2e-6,
    torque_offset: float = 0.1,
    natural_frequency: float = 25.0,
    damping_ratio: float = 0.8,
    integral_time: float = 3.0,
    starts_loaded: bool = False,
    ends_loaded: bool = False,
    seed: int = 0,
) -> SyntheticLog:
    """Generate a loading log with a known loading compliance per joint.

    Args:
        compliance: (n,) proportional compliance per joint ``c_p = 1/Kp``, rad/(N m); default
            the iiwa14 values of thesis table 5.1.
        fraction, point_fraction: the definition of the true loading compliance (section 5.4).
        torque_limit: (n,) N m; sets the load amplitudes and noise; default the iiwa14 limits for
            7 joints, else 100 N m.
        n_pulses: number of loads; each loads every joint with its own random sign and magnitude.
        rate: sample rate of the log, Hz.
        rest_start: rest at the start (the torque offset is taken from it), s.
        rest: (min, max) rest between loads, s (keep it several ``integral_time`` long so the
            overshoot has decayed before the next load).
        rise, release: (min, max) durations of the load rise and of the release, s.
        amplitude: (min, max) peak torque as a fraction of ``torque_limit``.
        load_probability: chance that a load acts on a given joint (a push on the end-effector
            need not load every joint); the other joints see no torque from it.
        torque_noise: torque sensor noise standard deviation as a fraction of ``torque_limit``.
        position_noise: encoder noise standard deviation, rad.
        torque_offset: constant torque offset (gravity at rest) as a fraction of ``torque_limit``
            (uniform in +-``torque_offset``).
        natural_frequency, damping_ratio, integral_time: controller dynamics, see
            :class:`JointController`.
        starts_loaded: the log begins halfway up the first load's rise (no rest before it; time
            starts at 0 there), like a hand-loading log started late.
        ends_loaded: the log ends halfway up the last load's rise.
        seed: random seed; equal seeds give identical logs.

    Returns:
        The log and its ground truth.
    """
    c = np.atleast_1d(np.asarray(compliance, dtype=float))
    if c.ndim != 1 or c.size == 0:
        raise ShapeError(f"compliance must have shape (n,), got {np.shape(compliance)}")
    if not np.all(np.isfinite(c)) or np.any(c <= 0):
        raise InputError(f"compliance must be finite and > 0 rad/(N m), got {c.tolist()}")
    n = c.size
    if torque_limit is None:
        lim = IIWA14_TORQUE_LIMIT.copy() if n == 7 else np.full(n, 100.0)
    else:
        lim = np.broadcast_to(np.asarray(torque_limit, dtype=float), (n,)).copy()
    if np.any(lim <= 0) or not np.all(np.isfinite(lim)):
        raise InputError(f"torque_limit must be finite and > 0 N m, got {lim.tolist()}")
    if not 0.0 <= load_probability <= 1.0:
        raise InputError(f"load_probability must be in [0, 1], got {load_probability}")
    if n_pulses < 1:
        raise InputError(f"n_pulses must be >= 1, got {n_pulses}")
    if rate <= 0:
        raise InputError(f"rate must be > 0 Hz, got {rate}")
    rng = np.random.default_rng(seed)
    joints = tuple(JointController(float(ci), natural_frequency, damping_ratio, integral_time) for ci in c)

    pulses = []
    t0 = rest_start
    for _ in range(n_pulses):
        r = rng.uniform(*rise)
        f = rng.uniform(*release)
        sign = rng.choice([-1.0, 1.0], size=n)
        mag = rng.uniform(*amplitude, size=n) * lim * (rng.random(n) < load_probability)
        pulses.append(Pulse(start=t0, rise=r, release=f, peak=sign * mag))
        t0 = t0 + r + f + rng.uniform(*rest)
    duration = t0
    time = np.arange(0.0, duration, 1.0 / rate)
    tau = np.zeros((time.size, n))
    for p in pulses:
        tau += _pulse_shape(time, p)[:, None] * p.peak[None, :]
    err = np.column_stack([_simulate(j, time, tau[:, k]) for k, j in enumerate(joints)])


    keep = np.ones(time.size, dtype=bool)
    if starts_loaded:
        keep &= time >= pulses[0].start + 0.5 * pulses[0].rise
    if ends_loaded:
        keep &= time <= pulses[-1].start + 0.5 * pulses[-1].rise
    true_c = np.empty(n)
    for k in range(n):
        idx = [np.zeros(0, dtype=np.int64)]
        for p in pulses:
            if p.peak[k] == 0.0:
                continue
            m = np.flatnonzero((time >= p.start) & (time <= p.start + p.rise) & keep)
            idx.append(m[np.abs(tau[m, k]) >= point_fraction * abs(p.peak[k])])
        idx = np.concatenate(idx)
        true_c[k] = loading_compliance(err[idx, k], tau[idx, k], fraction)

    q_cmd = np.broadcast_to(rng.uniform(-1.0, 1.0, size=n), (time.size, n)).copy()
    offset = rng.uniform(-torque_offset, torque_offset, size=n) * lim
    tau_log = tau + offset + rng.normal(0.0, 1.0, size=tau.shape) * (torque_noise * lim)
    q_msr = q_cmd + err + rng.normal(0.0, position_noise, size=err.shape)
    if starts_loaded or ends_loaded:
        t0 = float(time[keep][0])
        time, q_cmd, q_msr, tau_log, tau, err = (a[keep] for a in (time, q_cmd, q_msr, tau_log, tau, err))
        time = time - t0
        pulses = [Pulse(p.start - t0, p.rise, p.release, p.peak) for p in pulses]
    return SyntheticLog(time=time, q_cmd=q_cmd, q_msr=q_msr, tau_ext=tau_log, true_compliance=true_c, proportional_compliance=c.copy(),
                        tau_true=tau, error_true=err, torque_offset=offset, pulses=tuple(pulses),
                        joints=joints)
