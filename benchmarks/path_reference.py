"""An independent reference for whole-path optimisation (issue 23), written apart from
``stiffopt.path``: none of its sampling, IK, graph or refinement code is used.

For the iiwa14 (7 joints) on a path whose tool rotation is free:

1. **Own IK over the whole redundancy.** At every waypoint, a grid over the tool rotation phi
   (``n_phi`` values over [-pi, pi)) x the self-motion parameter q3 (``n_q3`` values over its range)
   x the 8 sign patterns of (q2, q4, q6): with phi and q3 fixed, the remaining 6 joints solve the full
   6-D pose by a batched damped Gauss-Newton on the pose error (finite-difference Jacobian of the
   forward kinematics), from a seed with the pattern's signs. Solutions within the joint limits
   shrunk by the margin and above the singularity margin (smallest singular value of the 5 task
   rows of the Jacobian) are kept.
2. **Layered bottleneck DP** under a step limit ``dp_step`` (the path's step limit, or the grid's
   spacing when that is coarser: the polish below restores the true limit), max-norm joins found
   with a k-d tree.
3. **SLSQP polish** in the full joint space: variables (q_0 .. q_{W-1}, t), minimise t subject to
   the 5 task equations per waypoint (position, tool axis orthogonal to the target's x and y),
   m_i(q_i) <= t, |q_{i+1} - q_i|_j <= max_joint_step, and the joint limits with margin.

Only the robot's forward kinematics and the metric's ``cost`` come from stiffopt (both tested
against Pinocchio and hand derivations elsewhere).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import cKDTree


def _rotvec_err(R, Rt):
    """(B, 3) rotation error log(Rt R^T) (rotation vector, base axes; scipy's, exact at any angle)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(Rt @ np.swapaxes(R, 1, 2)).as_rotvec()


def _pose_err(robot, Q, T):
    F = robot.fk(Q, check=False)
    return np.concatenate([T[:, :3, 3] - F[:, :3, 3], _rotvec_err(F[:, :3, :3], T[:, :3, :3])], axis=1)


def ik_fixed_joint(robot, T, seeds, fixed: int, iters: int = 60, h: float = 1e-7):
    """Gauss-Newton on the 6-D pose error with joint ``fixed`` held: (q (B, n), converged (B,))."""
    q = seeds.copy()
    free = [j for j in range(robot.n) if j != fixed]
    lam = 1e-4
    act = np.arange(q.shape[0])
    for _ in range(iters):
        e = _pose_err(robot, q[act], T[act])
        done = (np.linalg.norm(e, axis=1) < 1e-11)
        act, e = act[~done], e[~done]
        if act.size == 0:
            break
        J = np.empty((act.size, 6, len(free)))
        for k, j in enumerate(free):
            qp = q[act].copy()
            qp[:, j] += h
            J[:, :, k] = -(_pose_err(robot, qp, T[act]) - e) / h
        JT = np.swapaxes(J, 1, 2)
        dq = np.linalg.solve(JT @ J + lam * np.eye(len(free)), JT @ e[:, :, None])[:, :, 0]
        big = np.max(np.abs(dq), axis=1, keepdims=True)
        dq *= np.minimum(1.0, 0.3 / np.maximum(big, 1e-300))
        q[np.ix_(act, free)] += dq
    F = robot.fk(q, check=False)
    e = _pose_err(robot, q, T)
    same = np.einsum("bij,bij->b", F[:, :3, :3], T[:, :3, :3]) > 3 - 1e-9  # trace(R^T Rt): not the flip
    ok = (np.linalg.norm(e[:, :3], axis=1) < 1e-8) & (np.linalg.norm(e[:, 3:], axis=1) < 1e-7) & same
    return q, ok


def waypoint_grid(robot, T_target, lo, hi, n_phi=24, n_q3=21, seed=0):
    """Every configuration of the grid (module docstring) at one waypoint: (K, n) rad."""
    rng = np.random.default_rng(seed)
    phis = -np.pi + 2 * np.pi * np.arange(n_phi) / n_phi
    q3s = np.linspace(lo[2], hi[2], n_q3)
    signs = np.array([[a, b, c] for a in (1, -1) for b in (1, -1) for c in (1, -1)], float)
    P, Q3, S = np.meshgrid(np.arange(n_phi), np.arange(n_q3), np.arange(8), indexing="ij")
    P, Q3, S = P.ravel(), Q3.ravel(), S.ravel()
    c, s = np.cos(phis[P]), np.sin(phis[P])
    Rz = np.zeros((P.size, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1
    T = np.repeat(T_target[None], P.size, axis=0)
    T[:, :3, :3] = T_target[:3, :3] @ Rz
    seeds = lo + (hi - lo) * rng.random((P.size, robot.n))
    # joint 1 towards the target or away from it (reaching back over the shoulder), wrapped into
    # its limits
    az = np.arctan2(T_target[1, 3], T_target[0, 3]) + np.pi * (np.arange(P.size) % 2) + 0.3 * (rng.random(P.size) - 0.5)
    az = (az + np.pi) % (2 * np.pi) - np.pi
    seeds[:, 0] = np.clip(az, lo[0], hi[0])
    for k, j in enumerate((1, 3, 5)):
        seeds[:, j] = np.clip(signs[S, k] * (0.3 + 0.9 * rng.random(P.size)), lo[j], hi[j])
    seeds[:, 2] = q3s[Q3]
    q, ok = ik_fixed_joint(robot, T, seeds, fixed=2)
    q = q[ok]
    return q[np.all((q >= lo) & (q <= hi), axis=1)]


def task_rows(robot, Q, T_target):
    """(B, 5, n) task Jacobian rows: linear velocity and the tool axis's two rotation rows."""
    J = robot.jacobian(Q, check=False)  # base axes, [v; w]
    R = T_target[:3, :3]
    Jl = J[:, :3, :]
    Jw = np.einsum("ij,bjn->bin", R.T, J[:, 3:, :])
    return np.concatenate([Jl, Jw[:, :2, :]], axis=1)


def reference_path(tp, n_phi=24, n_q3=21, dp_step=None, polish=True, seed=0, maxiter=200):
    """``(Q (W, n), cost (W,))``: the reference's best path for ``objective: max``."""
    robot, W = tp.robot, tp.W
    lo = robot.lower + tp.options.limit_margin
    hi = robot.upper - tp.options.limit_margin
    s = tp.max_joint_step
    dp_step = max(s, 1.5 * 2 * np.pi / n_phi) if dp_step is None else dp_step
    layers, costs = [], []
    for i in range(W):
        q = waypoint_grid(robot, tp.T[i], lo, hi, n_phi, n_q3, seed + i)
        if q.shape[0]:
            sig = np.linalg.svd(task_rows(robot, q, tp.T[i]), compute_uv=False)[:, -1]
            q = q[sig >= tp.options.singularity_margin]
        c = np.asarray(tp.metric_at(i).cost(robot, q, tp.processes[i], check=False), float) if q.shape[0] else np.empty(0)
        if tp.checker is not None and q.shape[0]:
            c = np.where(tp.checker.clearance(q) >= tp.options.clearance, c, np.inf)
        layers.append(q)
        costs.append(c)
    # bottleneck DP
    val = costs[0].copy()
    back = []
    for i in range(1, W):
        tree = cKDTree(layers[i - 1])
        nb = tree.query_ball_point(layers[i], r=dp_step, p=np.inf)
        v = np.full(len(layers[i]), np.inf)
        b = np.zeros(len(layers[i]), int)
        for k, lst in enumerate(nb):
            if lst:
                lst = np.asarray(lst)
                j = lst[np.argmin(val[lst])]
                v[k], b[k] = max(val[j], costs[i][k]), j
        val = v
        back.append(b)
    k = int(np.argmin(val))
    if not np.isfinite(val[k]):
        raise RuntimeError("reference: no path through the grid under the DP step")
    path = [k]
    for b in reversed(back):
        path.append(int(b[path[-1]]))
    path.reverse()
    Q = np.array([layers[i][k] for i, k in enumerate(path)])
    if polish:
        Q = polish_minimax(tp, Q, lo, hi, maxiter=maxiter)
    c = np.array([float(tp.metric_at(i).cost(robot, Q[i][None], tp.processes[i], check=False)[0]) for i in range(W)])
    return Q, c


def polish_minimax(tp, Q, lo, hi, maxiter=200, h=1e-6):
    """SLSQP in the full joint space (module docstring, step 3)."""
    robot, W, n = tp.robot, tp.W, tp.robot.n
    s = tp.max_joint_step
    P = tp.T[:, :3, 3]
    X, Y = tp.T[:, :3, 0], tp.T[:, :3, 1]

    def costs(Qf):
        return np.array([float(tp.metric_at(i).cost(robot, Qf[i][None], tp.processes[i], check=False)[0])
                         for i in range(W)])

    def split(x):
        return x[:-1].reshape(W, n), x[-1]

    def eq(x):
        Qf, _ = split(x)
        F = robot.fk(Qf, check=False)
        z = F[:, :3, 2]
        return np.concatenate([(F[:, :3, 3] - P).ravel(), np.sum(z * X, 1), np.sum(z * Y, 1)])

    def eq_jac(x):
        Qf, _ = split(x)
        J = robot.jacobian(Qf, check=False)
        F = robot.fk(Qf, check=False)
        z = F[:, :3, 2]
        out = np.zeros((5 * W, W * n + 1))
        for i in range(W):
            out[3 * i:3 * i + 3, i * n:(i + 1) * n] = J[i, :3]
            dz = np.cross(J[i, 3:].T, z[i]).T  # dz/dq = w x z
            out[3 * W + i, i * n:(i + 1) * n] = X[i] @ dz
            out[4 * W + i, i * n:(i + 1) * n] = Y[i] @ dz
        return out

    D = np.zeros((2 * n * (W - 1), W * n + 1))
    for i in range(W - 1):
        for j in range(n):
            r = 2 * (i * n + j)
            D[r, (i + 1) * n + j], D[r, i * n + j] = -1, 1      # s - (q_{i+1} - q_i) >= 0
            D[r + 1, (i + 1) * n + j], D[r + 1, i * n + j] = 1, -1
    sv = np.full(D.shape[0], s - 1e-9)

    def ineq(x):
        Qf, t = split(x)
        return np.concatenate([t - costs(Qf), sv + D[:, :-1] @ x[:-1]])

    def ineq_jac(x):
        Qf, _ = split(x)
        c0 = costs(Qf)
        G = np.zeros((W, W * n + 1))
        G[:, -1] = 1
        for j in range(n):
            Qp = Qf.copy()
            Qp[:, j] += h
            G[np.arange(W), np.arange(W) * n + j] = -(costs(Qp) - c0) / h
        return np.vstack([G, D])

    x0 = np.r_[Q.ravel(), costs(Q).max()]
    bnds = [(lo[j], hi[j]) for _ in range(W) for j in range(n)] + [(None, None)]
    r = minimize(lambda x: x[-1], x0, jac=lambda x: np.r_[np.zeros(W * n), 1.0], method="SLSQP", bounds=bnds,
                 constraints=[{"type": "eq", "fun": eq, "jac": eq_jac}, {"type": "ineq", "fun": ineq, "jac": ineq_jac}],
                 options={"maxiter": maxiter, "ftol": 1e-12})
    Qn, _ = split(r.x)
    ok = np.max(np.abs(eq(r.x))) < 1e-7 and np.all(ineq(np.r_[r.x[:-1], costs(Qn).max()])[W:] >= -1e-9)
    return Qn if ok and costs(Qn).max() <= costs(Q).max() else Q
