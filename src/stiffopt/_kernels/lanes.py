"""Shared pieces of the compiled (numba) kernel family: the numba set-up and the first-compile notice,
the polynomial sine/cosine, the lane routines every kernel builds on (:func:`fk_frames`: joint
frames and TCP pose; :func:`jac_lanes`: geometric Jacobian at the TCP; :func:`wrench_lanes`: the
per-joint wrench sum ``dX = sum_k J_k c_k tau_k``; :func:`load_lanes`, :func:`workspace`), the packed
chain (:func:`chain_args`) and the thread split of batches (:func:`parallel_map`).

Lanes: ``L`` configurations at once in structure-of-arrays layout (lane index last), so inner loops
vectorise for a block of ``BLOCK`` configurations and degrade to scalar code for ``L = 1``.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import sys

import numpy as np

from ..kinematics import Chain

try:  # numba is a dependency, but keep the package importable without it
    import numba as _nb

    HAVE_NUMBA = True
except Exception:  # pragma: no cover - exercised only where numba is missing
    _nb = None
    HAVE_NUMBA = False

BLOCK = 64  # configurations per block: structure-of-arrays, so inner loops vectorise

# ---------------------------------------------------------------------------------------------
# compile notice: one line on stderr the first time a kernel has to be compiled in this process
_notice: dict = {"shown": False, "compiled": []}
# modules whose entry kernels the notice reports: {module: kernel names}; other kernel modules add theirs
_WATCHED: dict = {}


def _on_compile(name: str) -> None:
    if not _notice["shown"]:
        _notice["shown"] = True
        print("stiffopt: compiling kernels, first run only (cached afterwards; "
              "`stiffopt warmup` does it ahead)", file=sys.stderr, flush=True)
    _notice["compiled"].append(name)
    print(f"  compiling {name} ...", file=sys.stderr, flush=True)


if HAVE_NUMBA:
    from numba.core import event as _event
    from numba.core.caching import FunctionCache as _FunctionCache
    from numba.core.dispatcher import Dispatcher as _Dispatcher

    class _CompileListener(_event.Listener):
        """Reports the compilation (not the cache load) of every top-level stiffopt kernel: the
        entry kernels here and those of other stiffopt modules (e.g. the extended stiffness
        model's); kernels compiled inside another's compilation are part of it."""

        depth = 0

        def on_start(self, event):  # pragma: no cover - runs only when compiling
            d = event.data.get("dispatcher") if isinstance(event.data, dict) else None
            f = getattr(d, "py_func", None)
            if self.depth == 0 and str(getattr(f, "__module__", "")).startswith("stiffopt"):
                _on_compile(getattr(f, "__qualname__", "kernel").rsplit(".", 1)[-1])
            self.depth += 1

        def on_end(self, event):  # pragma: no cover
            self.depth = max(0, self.depth - 1)

    _event.register("numba:compile", _CompileListener())

    _jit = _nb.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
    from numba import literally

    _jit_inline = _nb.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
    # inlined into the caller's IR: compiled with the caller's flags (fastmath, error model)
    _inline = _nb.njit(inline="always")

    # -- sin and cos without libm calls (so loops vectorise): Cody-Waite reduction to
    #    [-pi/4, pi/4] and the fdlibm minimax polynomials; |x| < 1e5 rad (checked by callers)
    _PIO2_1 = 1.57079632673412561417e+00
    _PIO2_1T = 6.07710050650619224932e-11
    _S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
    _S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
    _C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
    _C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11

    @_jit_inline
    def _sincos(x):  # pragma: no cover - compiled
        k = np.floor(x * 0.63661977236758134308 + 0.5)
        r = (x - k * _PIO2_1) - k * _PIO2_1T
        z = r * r
        s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
        c = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
        n = np.int64(k)
        odd = (n & 1) != 0
        ss = c if odd else s
        cc = s if odd else c
        if (n & 2) != 0:
            ss = -ss
        if ((n + 1) & 2) != 0:
            cc = -cc
        return ss, cc

    @_jit_inline
    def fk_frames(G, kinds, qT, L, Rk, ok, T, LC):  # pragma: no cover - compiled
        """Every joint frame and the TCP pose of ``L`` configurations (lanes), base frame.

        G (n + 2, 12): rows 0..n the fixed placements [R row-major, p] (row n: tip to TCP),
        row n + 1 the base. qT (n, L) joint values. Out: Rk (n + 2, 9, L) row-major rotations
        and ok (n + 2, 3, L) origins: entries 0..n-1 the joint frames after their motion (z = the
        joint axis), n the TCP, n + 1 the base. T (9, L) is work space.
        """
        literally(LC)
        if LC > 0:
            L = LC
        n = kinds.shape[0]
        for b in range(L):
            for i in range(9):
                Rk[n + 1, i, b] = G[n + 1, i]
            for a in range(3):
                ok[n + 1, a, b] = G[n + 1, 9 + a]
        for k in range(n + 1):
            Rp = Rk[k - 1]  # k = 0: the base (entry n + 1)
            op = ok[k - 1]
            Rn = Rk[k]
            on = ok[k]
            for a in range(3):
                for b in range(L):
                    on[a, b] = op[a, b]
            # p += R pf[k] (zero entries of pf skipped: uniform over lanes)
            for j in range(3):
                f = G[k, 9 + j]
                if f != 0.0:
                    for a in range(3):
                        for b in range(L):
                            on[a, b] += Rp[3 * a + j, b] * f
            direct = k == n or kinds[k] != 0
            D = Rn if direct else T
            # R Rf[k], one column at a time; most fixed rotations are signed permutations
            for c in range(3):
                g0 = G[k, c]
                g1 = G[k, 3 + c]
                g2 = G[k, 6 + c]
                nz = (g0 != 0.0) + 2 * (g1 != 0.0) + 4 * (g2 != 0.0)
                for a in range(3):
                    i = 3 * a + c
                    if nz == 1:
                        for b in range(L):
                            D[i, b] = Rp[3 * a, b] * g0
                    elif nz == 2:
                        for b in range(L):
                            D[i, b] = Rp[3 * a + 1, b] * g1
                    elif nz == 4:
                        for b in range(L):
                            D[i, b] = Rp[3 * a + 2, b] * g2
                    else:
                        for b in range(L):
                            D[i, b] = Rp[3 * a, b] * g0 + Rp[3 * a + 1, b] * g1 + Rp[3 * a + 2, b] * g2
            if k == n:
                break
            if direct:  # prismatic: along the new z
                for a in range(3):
                    for b in range(L):
                        on[a, b] += Rn[3 * a + 2, b] * qT[k, b]
            else:
                for b in range(L):
                    sn, cs = _sincos(qT[k, b])
                    for a in range(3):
                        x = T[3 * a, b]
                        y = T[3 * a + 1, b]
                        Rn[3 * a, b] = cs * x + sn * y
                        Rn[3 * a + 1, b] = cs * y - sn * x
                        Rn[3 * a + 2, b] = T[3 * a + 2, b]

    @_jit_inline
    def jac_lanes(kinds, L, Rk, ok, tcp_axes, J, LC):  # pragma: no cover - compiled
        """J (6, n, L) at the TCP point, rows [v; w], base axes (or TCP axes), from
        :func:`fk_frames`' output."""
        literally(LC)
        if LC > 0:
            L = LC
        n = kinds.shape[0]
        R = Rk[n]
        p = ok[n]
        o = ok
        for k in range(n):
            rev = kinds[k] == 0
            for b in range(L):
                z0 = Rk[k, 2, b]
                z1 = Rk[k, 5, b]
                z2 = Rk[k, 8, b]
                if rev:
                    dx = p[0, b] - o[k, 0, b]
                    dy = p[1, b] - o[k, 1, b]
                    dz = p[2, b] - o[k, 2, b]
                    v0 = z1 * dz - z2 * dy
                    v1 = z2 * dx - z0 * dz
                    v2 = z0 * dy - z1 * dx
                    w0 = z0
                    w1 = z1
                    w2 = z2
                else:
                    v0 = z0
                    v1 = z1
                    v2 = z2
                    w0 = 0.0
                    w1 = 0.0
                    w2 = 0.0
                if tcp_axes:
                    for a in range(3):
                        J[a, k, b] = R[a, b] * v0 + R[3 + a, b] * v1 + R[6 + a, b] * v2
                        J[3 + a, k, b] = R[a, b] * w0 + R[3 + a, b] * w1 + R[6 + a, b] * w2
                else:
                    J[0, k, b] = v0
                    J[1, k, b] = v1
                    J[2, k, b] = v2
                    J[3, k, b] = w0
                    J[4, k, b] = w1
                    J[5, k, b] = w2

    @_inline
    def wrench_lanes(kinds, cq, L, Rk, ok, Fb, dX, tau=None):  # pragma: no cover - compiled
        """The per-joint wrench sum ``dX (6, L) = sum_k J_k c_k (J_k^T F - tau_k)`` for F = Fb (6, L),
        all at the TCP point in base axes, without forming J: ``J_k^T F = z_k . (m + (p - o_k) x f)``
        (revolute), ``z_k . f`` (prismatic); ``tau`` (n, L) a joint torque taken off first
        (the gravity sag), None for none. Inlined (``inline="always"``): it is compiled with the
        caller's floating-point flags, so every family keeps its own rounding."""
        n = kinds.shape[0]
        p = ok[n]
        o = ok
        for a in range(6):
            for b in range(L):
                dX[a, b] = 0.0
        for k in range(n):
            ck = cq[k]
            if kinds[k] == 0:
                for b in range(L):
                    dx = p[0, b] - o[k, 0, b]
                    dy = p[1, b] - o[k, 1, b]
                    dz = p[2, b] - o[k, 2, b]
                    z0 = Rk[k, 2, b]
                    z1 = Rk[k, 5, b]
                    z2 = Rk[k, 8, b]
                    u0 = z1 * dz - z2 * dy
                    u1 = z2 * dx - z0 * dz
                    u2 = z0 * dy - z1 * dx
                    s = (u0 * Fb[0, b] + u1 * Fb[1, b] + u2 * Fb[2, b]
                         + z0 * Fb[3, b] + z1 * Fb[4, b] + z2 * Fb[5, b])
                    if tau is not None:
                        s = s - tau[k, b]
                    t = ck * s
                    dX[0, b] += t * u0
                    dX[1, b] += t * u1
                    dX[2, b] += t * u2
                    dX[3, b] += t * z0
                    dX[4, b] += t * z1
                    dX[5, b] += t * z2
            else:
                for b in range(L):
                    z0 = Rk[k, 2, b]
                    z1 = Rk[k, 5, b]
                    z2 = Rk[k, 8, b]
                    s = z0 * Fb[0, b] + z1 * Fb[1, b] + z2 * Fb[2, b]
                    if tau is not None:
                        s = s - tau[k, b]
                    t = ck * s
                    dX[0, b] += t * z0
                    dX[1, b] += t * z1
                    dX[2, b] += t * z2

    @_inline
    def wrench_in_base(R, L, F, Fi, Fb, tcp_axes):  # pragma: no cover - compiled
        """Fb (6, L) = the wrenches of rows Fi..Fi+L-1 of F (M, 6) (M = 1: one shared) in base axes;
        ``tcp_axes``: F is in TCP axes (rotated by R (9, L), the TCP's rotation). Inlined."""
        shared = F.shape[0] == 1
        if tcp_axes:
            for b in range(L):
                r = 0 if shared else Fi + b
                for h in range(2):
                    f0 = F[r, 3 * h]
                    f1 = F[r, 3 * h + 1]
                    f2 = F[r, 3 * h + 2]
                    for a in range(3):
                        Fb[3 * h + a, b] = R[3 * a, b] * f0 + R[3 * a + 1, b] * f1 + R[3 * a + 2, b] * f2
        else:
            for b in range(L):
                r = 0 if shared else Fi + b
                for a in range(6):
                    Fb[a, b] = F[r, a]

    @_inline
    def to_tcp(R, L, dX, dY, tcp_axes):  # pragma: no cover - compiled
        """dY (6, L) = dX (6, L) (base axes) in TCP axes (R^T per half; ``tcp_axes`` False: a copy). Inlined."""
        if tcp_axes:
            for b in range(L):
                for h in range(2):
                    x0 = dX[3 * h, b]
                    x1 = dX[3 * h + 1, b]
                    x2 = dX[3 * h + 2, b]
                    for a in range(3):
                        dY[3 * h + a, b] = R[a, b] * x0 + R[3 + a, b] * x1 + R[6 + a, b] * x2
        else:
            for a in range(6):
                for b in range(L):
                    dY[a, b] = dX[a, b]

    @_inline
    def metric_lanes(Ttol, L, d, acc, start, m_out):  # pragma: no cover - compiled
        """m_out[start + b] = sqrt(d_b^T T d_b) for the lanes d (6, L) (eq. 3.11), summed over T's
        non-zero entries in T's order into acc (L,). Inlined."""
        for b in range(L):
            acc[b] = 0.0
        for a in range(6):
            for c in range(6):
                t = Ttol[a, c]
                if t != 0.0:
                    for b in range(L):
                        acc[b] += d[a, b] * t * d[c, b]
        for b in range(L):
            m_out[start + b] = np.sqrt(max(acc[b], 0.0))

    @_jit_inline
    def _load_lanes(q, start, L, qT, LC):  # pragma: no cover - compiled
        literally(LC)
        if LC > 0:
            L = LC
        n = qT.shape[0]
        big = 0.0
        for b in range(L):
            for k in range(n):
                v = q[start + b, k]
                qT[k, b] = v
                big = max(big, abs(v))
        return big

    @_jit_inline
    def _libm_lanes(G, kinds, qT, L, Rk, ok, T, LC):  # pragma: no cover - compiled
        literally(LC)
        if LC > 0:
            L = LC
        # |q| >= 1e5 rad somewhere in the block: reduce with libm first (exact), then the fast path
        n = kinds.shape[0]
        for k in range(n):
            if kinds[k] == 0:
                for b in range(L):
                    qT[k, b] = np.arctan2(np.sin(qT[k, b]), np.cos(qT[k, b]))
        fk_frames(G, kinds, qT, L, Rk, ok, T, LC)

    @_jit_inline
    def workspace(n, L, LC):  # pragma: no cover - compiled
        """``(qT (n, L), Rk (n + 2, 9, L), ok (n + 2, 3, L), T (9, L))`` for :func:`fk_frames`."""
        literally(LC)
        if LC > 0:
            L = LC
        return np.empty((n, L)), np.empty((n + 2, 9, L)), np.empty((n + 2, 3, L)), np.empty((9, L))

    @_jit_inline
    def load_lanes(G, kinds, q, start, L, qT, Rk, ok, T, LC):  # pragma: no cover - compiled
        """fk_frames of rows start..start+L-1 of q (N, n)."""
        literally(LC)
        if LC > 0:
            L = LC
        if _load_lanes(q, start, L, qT, LC) < 1e5:
            fk_frames(G, kinds, qT, L, Rk, ok, T, LC)
        else:
            _libm_lanes(G, kinds, qT, L, Rk, ok, T, LC)

    # -------------------------------------------------------------------- the lane scaffold, once
    @_inline
    def no_scratch(n, L):  # pragma: no cover - compiled
        """A body's scratch space when it needs none."""
        return ()

    def _fingerprint(v):
        """What a captured value contributes to a factory kernel's cache key: a kernel by its
        module, name, bytecode and source file's stamp (numba's own rule: a change of the file
        invalidates its kernels); a plain constant by its repr."""
        if isinstance(v, _Dispatcher):
            f = v.py_func
            path = inspect.getfile(f)
            st = os.stat(path)
            return (f.__module__, f.__qualname__, path, st.st_mtime_ns, st.st_size,
                    hashlib.sha256(f.__code__.co_code).hexdigest())
        if v is None or isinstance(v, (bool, int, float, str)):
            return (type(v).__name__, repr(v))
        raise TypeError(f"a lane kernel captures {type(v).__name__}; only kernels and constants")

    class _FactoryCache(_FunctionCache):
        """numba's disk cache for a kernel made by :func:`lane_kernel` (a closure). numba keys a
        closure's entries on its pickled cell contents, and a pickled kernel carries a random
        per-process id, so a closure over a kernel would miss its cache in every new process;
        this key takes :func:`_fingerprint` of each captured value instead."""

        def _index_key(self, sig, codegen):
            f = self._py_func
            cells = tuple(_fingerprint(c.cell_contents) for c in f.__closure__ or ())
            return (sig, codegen.magic_tuple(), (hashlib.sha256(f.__code__.co_code).hexdigest(),
                                                 hashlib.sha256(repr(cells).encode()).hexdigest()))

    def lane_kernel(name, body, scratch=no_scratch, LC=0, jit=None):
        """The batch kernel ``name(lo, hi, G, kinds, q, args)`` over rows lo..hi-1 of q (N, n),
        made from a per-lane ``body`` (the block/lane loop written once).

        The kernel allocates the FK workspace (:func:`workspace`) and ``W = scratch(n, L0)``
        (a tuple of the body's work arrays, ``L0`` lanes), then for every block of ``L`` rows
        (``BLOCK`` lanes, or ``LC`` > 0 configurations at a time: ``LC = 1`` the scalar code of
        single calls) loads the lanes and their frames (:func:`load_lanes`) and calls
        ``body(kinds, start, L, Rk, ok, W, args, LC)``, which computes rows start..start+L-1 from
        the joint frames ``Rk``, ``ok`` and writes them into the outputs in ``args`` (the tuple of
        the body's inputs and outputs: a tuple, not star-arguments, so that a call from compiled
        code uses the kernel compiled for Python callers instead of compiling it again). ``body`` and
        ``scratch`` are ``inline="always"`` kernels: they are compiled into the kernel with its
        flags (``jit``: the numba decorator, default this package's; a family with other
        floating-point flags passes its own). Cached on disk like every kernel (:class:`_FactoryCache`).
        """

        def kernel(lo, hi, G, kinds, q, args):  # pragma: no cover - compiled
            STEP = BLOCK if LC == 0 else LC
            n = kinds.shape[0]
            L0 = min(STEP, hi - lo)
            qT, Rk, ok, T = workspace(n, L0, LC)
            W = scratch(n, L0)
            for start in range(lo, hi, STEP):
                L = min(STEP, hi - start)
                if LC > 0:
                    L = LC
                load_lanes(G, kinds, q, start, L, qT, Rk, ok, T, LC)
                body(kinds, start, L, Rk, ok, W, args, LC)

        kernel.__name__ = kernel.__qualname__ = name
        kernel.__module__ = body.py_func.__module__
        kernel.__doc__ = (f"{body.py_func.__doc__ or name} ({'blocks of BLOCK lanes' if LC == 0 else f'{LC} at a time'};"
                          " made by :func:`stiffopt._kernels.lanes.lane_kernel`)")
        d = (jit or _jit)(kernel)
        d._cache = _FactoryCache(kernel)
        return d

    def lane_kernels(name, body, scratch=no_scratch, jit=None):
        """``(name, name1)``: :func:`lane_kernel` in blocks of ``BLOCK`` lanes and one
        configuration at a time (scalar code, for tiny batches and single calls)."""
        return (lane_kernel(name, body, scratch, 0, jit), lane_kernel(name + "1", body, scratch, 1, jit))


# ------------------------------------------------------------------------------------ wrappers
def chain_args(chain) -> tuple[np.ndarray, np.ndarray]:
    """The packed chain ``(G (n + 2, 12), kinds (n,) int64)`` the kernels take, cached on the chain.

    ``G[k] = [R_fixed[k] (row-major), p_fixed[k]]`` for k = 0..n (n: the tip-to-TCP placement),
    ``G[n + 1] = [R_base, p_base]``.
    """
    cached = chain.__dict__.get("_kernel_args")
    if cached is not None:
        return cached
    n = chain.n
    G = np.empty((n + 2, 12))
    G[: n + 1, :9] = np.asarray(chain.R_fixed, float).reshape(n + 1, 9)
    G[: n + 1, 9:] = chain.p_fixed
    G[n + 1, :9] = np.asarray(chain.R_base, float).reshape(9)
    G[n + 1, 9:] = chain.p_base
    out = (G, np.ascontiguousarray(chain.kinds, dtype=np.int64))
    object.__setattr__(chain, "_kernel_args", out)  # frozen dataclass: a private cache slot
    return out


def _vec(a) -> np.ndarray:
    """``a`` as a C-contiguous, writeable float64 array (one kernel specialisation for all inputs)."""
    if type(a) is np.ndarray and a.dtype == np.float64:
        f = a.flags
        if f.c_contiguous and f.writeable:
            return a
    a = np.ascontiguousarray(a, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


def _flat(q: np.ndarray, n: int) -> tuple[np.ndarray, tuple[int, ...]]:
    q = _vec(q)
    return q.reshape(-1, n), q.shape[:-1]


def _threads(N: int, threads: int | None) -> int:
    if threads is None:
        threads = _DEFAULT_THREADS
    if threads <= 0:
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(int(threads), N // (4 * BLOCK)))


def _env_threads() -> int:
    v = os.environ.get("STIFFOPT_THREADS", "").strip()
    try:
        return int(v) if v else 1
    except ValueError:
        return 1


_DEFAULT_THREADS = _env_threads()


def parallel_map(kernel, N: int, threads: int | None, args: tuple) -> None:
    """Run ``kernel(lo, hi, *args)`` (a :func:`lane_kernel`) over rows 0..N-1, split into contiguous
    ranges over ``threads`` threads (the kernels release the GIL). ``threads`` None: the default
    (:func:`set_threads`, initially 1 or the ``STIFFOPT_THREADS`` environment variable);
    0: every core. Batches under a few blocks per thread stay on one thread."""
    t = _threads(N, threads)
    if t <= 1:
        kernel(0, N, *args)
        return
    from concurrent.futures import ThreadPoolExecutor

    step = -(-N // t)
    step = -(-step // BLOCK) * BLOCK
    with ThreadPoolExecutor(t) as ex:
        futs = [ex.submit(kernel, s, min(N, s + step), *args) for s in range(0, N, step)]
        for f in futs:
            f.result()


def set_threads(threads: int) -> None:
    """Default number of threads of the batched kernels (0: every core; 1: one, the default)."""
    global _DEFAULT_THREADS
    _DEFAULT_THREADS = int(threads)




def warm_chain(n: int):
    """A chain of ``n`` revolute joints about z with identity placements: the argument types every
    kernel is compiled for by the families' ``warmup_steps`` (the values do not matter)."""
    R = np.broadcast_to(np.eye(3), (n + 1, 3, 3)).copy()
    return Chain(R, np.zeros((n + 1, 3)), np.zeros(n, dtype=np.int8), np.eye(3), np.zeros(3))
