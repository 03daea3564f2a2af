"""The compiled (numba) kernel package: one module per kernel family on shared lane routines.

* :mod:`~stiffopt._kernels.lanes`: numba set-up, the first-compile notice, the polynomial sine and
  cosine, the lane routines every family builds on (:func:`fk_frames`: joint frames and TCP pose;
  :func:`jac_lanes`: geometric Jacobian at the TCP; :func:`wrench_lanes`: the per-joint wrench sum
  ``tau_k = z_k . (m + (p - o_k) x f)``, ``dX = sum_k J_k c_k tau_k``), the block/lane loop written
  once (:func:`lane_kernel`: a batch kernel from a per-lane body), the packed chain
  (:func:`chain_args`) and the thread split of batches;
* :mod:`~stiffopt._kernels.vjm`: FK, Jacobian, VJM ``C_x = J C_q J^T``, deflection, the fused
  tolerance metric ``q -> m`` (eq. 3.11), configuration checks, single calls;
* :mod:`~stiffopt._kernels.ik`: the Levenberg-Marquardt IK loop and task residual rows;
* :mod:`~stiffopt._kernels.extended`: the extended stiffness model (link, tool and base
  compliance; :class:`stiffopt.stiffness.ExtendedVJM`);
* :mod:`~stiffopt._kernels.refine`: the compiled steps of the search's local refinement;
* :mod:`~stiffopt._kernels.gravity`: the generalised gravity torque and the gravity sag (:mod:`stiffopt.gravity`).

Lanes are ``L`` configurations at once in structure-of-arrays layout (lane index last), so inner
loops vectorise (SIMD) for a block of ``BLOCK`` configurations and degrade to scalar code for one
configuration (``L = 1``, used by IK and single calls). The formulas are those of
:mod:`stiffopt.kinematics`, whose numpy functions are the test oracle; tests check both against
Pinocchio to 1e-12.

Every kernel compiles lazily on first use and is cached on disk (``cache=True``; the batch kernels
made by :func:`~stiffopt._kernels.lanes.lane_kernel` too, under a key that is stable across
processes: :class:`~stiffopt._kernels.lanes._FactoryCache`). Each family
module has a ``warmup_steps()`` (its kernels with the argument types stiffopt uses); :func:`warmup`
runs those of every module in :data:`FAMILIES`, so a new family is one module plus one entry in that
tuple, and this package imports nothing outside the core (kinematics).
"""

from __future__ import annotations

import importlib

from .ik import solve_lm, task_rows
from .lanes import (
    _WATCHED,
    BLOCK,
    HAVE_NUMBA,
    _CompileListener,
    _notice,
    _vec,
    chain_args,
    parallel_map,
    set_threads,
)
from .vjm import (
    MODE_C,
    MODE_DX,
    MODE_LIMITS,
    MODE_M,
    MODE_TCP,
    SMALL,
    check_q,
    compliance_tcp,
    deflection_tcp,
    fk_jacobian,
    fk_only,
    one_pack,
    tolerance_from_compliance,
    tolerance_metric,
)
from .ik import KERNELS as _IK_KERNELS
from .vjm import KERNELS as _VJM_KERNELS

if HAVE_NUMBA:
    from .ik import solve_lm_kernel, task_rows_batch  # noqa: F401
    from .vjm import kin_one, tolerance_from_c, vjm_one  # noqa: F401

KERNELS = _VJM_KERNELS + _IK_KERNELS

#: the kernel family modules whose ``warmup_steps()`` :func:`warmup` runs, in order
FAMILIES = ("vjm", "ik", "extended", "refine", "gravity")

__all__ = ["HAVE_NUMBA", "BLOCK", "chain_args", "fk_jacobian", "fk_only", "compliance_tcp",
           "tolerance_metric", "deflection_tcp", "tolerance_from_compliance", "check_q",
           "solve_lm", "task_rows", "parallel_map", "set_threads", "warmup", "KERNELS", "FAMILIES",
           "one_pack", "vjm_one", "kin_one", "SMALL", "MODE_C", "MODE_DX", "MODE_M", "MODE_LIMITS",
           "MODE_TCP", "_CompileListener", "_notice", "_WATCHED", "_vec"]


def warmup(progress=None) -> list[str]:
    """Compile (or load from the disk cache) every kernel with the argument types stiffopt uses.

    Args:
        progress: called with ``(i, total, name)`` before each kernel.

    Returns:
        the names of the kernels that had to be compiled (empty when all were cached).
    """
    if not HAVE_NUMBA:
        return []
    before = len(_notice["compiled"])
    steps = []
    for fam in FAMILIES:
        steps += importlib.import_module(f".{fam}", __name__).warmup_steps()
    for i, (name, fn) in enumerate(steps):
        if progress is not None:
            progress(i, len(steps), name)
        fn()
    return list(_notice["compiled"][before:])
