"""Running a study: local process pool (default) or Dask distributed, writing results as they come.

The parent process owns the store: it skips finished targets, sends the rest to workers in small
chunks, and commits every chunk's results in one small transaction as soon as it arrives. Workers
never touch the store.

The parent builds the evaluator once (robot with its meshes and compliances, process, metrics,
obstacles: :class:`~stiffopt.study.build.StudyContext`) and workers use that object, never the
config's files: forked pool workers inherit it (and the numba kernels, loaded in the parent by
evaluating the first targets there before the fork), Dask workers receive it pickled with the job
(:class:`Payload`, checked against the worker's stiffopt and Python versions), so a scheduler and
workers started anywhere, with no access to the client's folders, give the same results. Results do not depend on the backend, the worker count or the order of
execution: each target's search seed is derived from the study seed and the target index
(:func:`stiffopt.study.evaluate.target_seed`), and each target is optimised independently.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import stiffopt

from ..errors import IncompatibleError, InputError, WorkerTimeoutError
from ..fileio import os_reason, record_inputs, refuse_symlink
from ..limits import check
from . import build
from .config import Study, study_from_dict
from .evaluate import (  # noqa: F401  (make_jobs re-exported)
    Factory,
    Job,
    factory_name,
    make_jobs,
    optimise_evaluator,
    target_seed,
)
from .outputs import check_outputs
from .recommend import StoreCache, recommend
from .record import TargetResult
from .results import load_results
from .robust import RobustSettings
from .seeding import neighbour_seeding
from .store import STORE_NAME, ResultsStore, check_folder, held_lock_fds

__all__ = ["RunInfo", "run_study", "default_workers", "make_jobs", "Payload", "robust_stage", "batch_backend", "recommend_results"]


def default_workers() -> int:
    """All cores available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class RunInfo:
    """What a run did.

    Attributes:
        out_dir: the results folder.
        n_targets: targets in the study.
        skipped: targets already in the store (resumed).
        computed: targets computed by this run.
        elapsed: wall time of the computation, s.
        backend: ``"serial"``, ``"process-pool"`` or ``"dask"``.
        workers: worker count.
        seeding: neighbour-seeding summary (or None).
    """

    out_dir: Path
    n_targets: int
    skipped: int
    computed: int
    elapsed: float
    backend: str
    workers: int
    seeding: dict | None = None
    config_sha256: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    recommendation: Any = None  # the RecommendationSet of the robust stage (None when not run)


def _chunks(jobs: Sequence[Job], workers: int, chunk_size: int | None) -> list[list[Job]]:
    if chunk_size is None:  # small chunks: results arrive (and are committed) often
        chunk_size = max(1, min(4, math.ceil(len(jobs) / (4 * workers))))
    return [list(jobs[k:k + chunk_size]) for k in range(0, len(jobs), chunk_size)]


def run_study(
    study: Study,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    new: bool = False,
    evaluator: Factory = optimise_evaluator,
    progress: bool | Any = True,
    chunk_size: int | None = None,
    stiffopt_version: str | None = None,
    on_results: Callable[[list[TargetResult]], None] | None = None,
    force_workers: bool = False,
    force: bool = False,
    worker_timeout: float | None = None,
    connect_timeout: float | None = None,
    robust: bool = True,
) -> RunInfo:
    """Run (or resume) a study into ``out_dir/results.sqlite``.

    Args:
        study: the validated study.
        out_dir: results folder.
        workers: worker processes (default: all cores); 1 runs in this process.
        scheduler: ``None`` for the local process pool, ``"local"`` for a Dask ``LocalCluster``
            with ``workers`` workers, or a Dask scheduler address (``tcp://host:8786``).
        new: discard an existing store and start over.
        evaluator: evaluator factory (module-level function, see :mod:`stiffopt.study.evaluate`).
        progress: show a rich progress bar (True), or a ``rich.console.Console`` to draw it on.
        chunk_size: targets per work item (default: small, at most 4).
        stiffopt_version: recorded in (and checked against) the store; default the package's.
        on_results: called in the parent with every committed chunk (a list of
            :class:`~stiffopt.study.record.TargetResult`; tests use it to interrupt).
        force_workers: use ``workers`` even above the core count (default: warn and cap).
        force: write into an existing ``out_dir`` that holds other files but no stiffopt store
            (beside them; a file stiffopt did not write is never overwritten).
        worker_timeout: progress deadline, s (default :data:`WORKER_TIMEOUT`): when no worker
            (process pool or Dask) finishes a target for this long, the run stops with a
            :class:`~stiffopt.errors.WorkerTimeoutError` naming the workers; finished targets stay
            in the store and the same call resumes. ``0`` waits forever.
        connect_timeout: seconds to reach a Dask scheduler (TCP connection and Dask handshake;
            default :data:`CONNECT_TIMEOUT`).
        robust: run the recommendation's stage (:func:`robust_stage`: the misplacement test, the
            margin trade-off, the placement refinement) after the targets.

    Returns:
        a :class:`RunInfo`.

    Raises:
        StoreError: the store is locked, corrupt, foreign or from another config/version.
        ConfigError: the config yields no target.
        InputError: the scheduler address is malformed, unreachable or not a Dask scheduler.
        WorkerTimeoutError: no worker finished a target within ``worker_timeout``.
    """
    version = stiffopt_version or stiffopt.__version__
    if workers is not None and workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    workers = _capped_workers(workers, force_workers)
    _check_scheduler(scheduler)
    deadline = _timeout(worker_timeout, WORKER_TIMEOUT, "--worker-timeout")
    connect = _timeout(connect_timeout, CONNECT_TIMEOUT, "--connect-timeout")
    if connect is None:
        raise InputError("--connect-timeout must be > 0 s (a scheduler that never answers would "
                         "hang the study)")
    if scheduler not in (None, "local"):  # unreachable or not Dask: one line before any work
        _probe_scheduler(scheduler, connect)
    if check_folder(out_dir, force):  # an existing folder: it must be stiffopt's (or --force),
        check_outputs(out_dir)  # and results.csv, report/ ours: refused before any work
    with record_inputs() as inputs:  # every file the study reads, hashed (a change refuses resume)
        targets = study.targets()
        config_json = study.config_json()
        prepared = _check_buildable(study, evaluator)
    joint_names = prepared.joint_names
    with ResultsStore.open(out_dir, config_json=config_json, targets=targets.table(),
                           placements=targets.placements, stiffopt_version=version, new=new,
                           force=force,
                           inputs=_relative_inputs(inputs, study.base_dir),
                           extra_meta={"metrics": study.metric_names, "joint_names": joint_names,
                                       "base_dir": str(study.base_dir),
                                       "unchecked_links": prepared.unchecked_links,
                                       "evaluator": factory_name(evaluator)}
                           ) as store:
        done = store.finished()
        todo = [i for i in range(len(targets)) if i not in done]
        n_workers = workers or default_workers()
        jobs = make_jobs(study, targets, todo)
        t0 = time.perf_counter()
        timing = _Timing(deadline, connect)
        backend = _execute(store, jobs, prepared, n_workers, scheduler, progress, chunk_size,
                           len(targets), len(done), on_results, timing=timing)
        elapsed = time.perf_counter() - t0
        info = RunInfo(Path(out_dir), len(targets), len(done), len(todo), elapsed, backend, n_workers,
                       config_sha256=store.meta.config_sha256)
        if study.spec.neighbour_seeding.enabled:
            info.seeding = neighbour_seeding(
                store, study, targets, lambda js, transform, label: _execute(
                    store, js, prepared, n_workers, scheduler, progress, chunk_size, len(js), 0,
                    on_results, transform=transform, label=label, timing=timing))
        if robust:
            t1 = time.perf_counter()
            store.set_meta("recommend", study.recommend_settings())
            with batch_backend(prepared, n_workers, scheduler, progress,
                               scratch=Path(store.path).parent / ".dask-scratch",
                               worker_timeout=timing.worker_timeout, store_path=store.path) as run:
                info.recommendation = robust_stage(store, run)
            info.extra["robust_elapsed"] = time.perf_counter() - t1
        return info


#: default progress deadline, s: a run stops when no worker finishes a target for this long
WORKER_TIMEOUT = 600.0
#: default time to reach a Dask scheduler (TCP connection and handshake), s
CONNECT_TIMEOUT = 10.0


@dataclass(frozen=True)
class _Timing:
    worker_timeout: float | None  # None: wait forever
    connect_timeout: float | None


def _timeout(value: float | None, default: float, name: str) -> float | None:
    """A timeout in s: ``None`` -> ``default``, ``0`` -> None (no deadline); negative, NaN or
    inf refused."""
    if value is None:
        return default
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value < 0:
        raise InputError(f"{name} must be a finite number of seconds >= 0 (0: no deadline), got "
                         f"{value!r}")
    return float(value) or None


def robust_stage(store, run, *, margins: dict | None = None, tolerance: dict | None = None):
    """The recommendation's stage on an open store: the misplacement test of the leading
    placements, the margin trade-off and the placement refinement, computing (with ``run``) only
    the re-optimisations the store lacks. Returns the
    :class:`~stiffopt.study.recommend.RecommendationSet`."""
    res = load_results(Path(store.path).parent)
    cfg = dict(res.config)
    if tolerance:
        cfg["placement_tolerance"] = {**(cfg.get("placement_tolerance") or {}), **tolerance}
    settings = RobustSettings.from_config(cfg, margins)
    return recommend(res, settings=settings, cache=StoreCache(store), run=run, tradeoff=True,
                     refine=cfg.get("refine_placement") or {})


def recommend_results(out_dir: str | Path, *, tolerance: dict | None = None, margins: dict | None = None,
                      workers: int | None = None, scheduler: str | None = None, progress=False):
    """Re-rank a finished study from its store (``stiffopt recommend OUT``): the misplacement test
    with ``tolerance`` (``{"xyz": m, "rpy_deg": deg}``, default the stored settings) and
    ``margins`` (``{"joint_limit": rad, "singularity": ..., "clearance": m}`` replacing the
    search's), computing only the re-optimisations the store lacks; the settings used become the
    store's ``recommend`` metadata (so report and viewer show the same ranking). Returns the
    :class:`~stiffopt.study.recommend.RecommendationSet`.

    Raises:
        StoreError: no store, locked or damaged.
    """
    workers = _capped_workers(workers, False) or default_workers()
    _check_scheduler(scheduler)
    with ResultsStore.open_existing(out_dir) as store:
        meta = store.meta
        base_dir = str(meta.extra.get("base_dir") or ".")
        settings = dict(meta.extra.get("recommend") or {})
        if not settings:  # a store from before the recommend metadata: the study's defaults
            settings = study_from_dict(meta.config, base_dir=base_dir).recommend_settings()
        if tolerance:
            settings["placement_tolerance"] = {**settings.get("placement_tolerance", {}), **tolerance}
        if margins is not None:
            settings["margin_overrides"] = dict(margins)
        store.set_meta("recommend", settings)
        backend: list = []

        def run(jobs):  # the evaluator (robot, meshes, kernels) is built only if something is missing
            if not backend:
                ctx = build.StudyContext.from_config(meta.config, base_dir)
                b = batch_backend(_Prepared(ctx.evaluate, list(ctx.robot.joint_names)), workers, scheduler,
                                  progress, scratch=Path(store.path).parent / ".dask-scratch")
                backend.append((b, b.__enter__()))
            return backend[0][1](jobs)

        try:
            return robust_stage(store, run)
        finally:
            if backend:
                backend[0][0].__exit__(*sys.exc_info())


class batch_backend:
    """A context manager giving ``run(jobs) -> results`` (in job order) on the study's backend,
    kept open for many small batches (the misplacement test, the refinement's evaluations): this
    process (1 worker), a forked process pool, or a Dask cluster (local or at ``scheduler``)."""

    def __init__(self, prepared: "_Prepared", workers: int, scheduler: str | None, progress=False,
                 scratch: Path | None = None, worker_timeout: float | None = WORKER_TIMEOUT,
                 store_path=None) -> None:
        self.prepared, self.workers, self.scheduler = prepared, workers, scheduler
        # the progress deadline of the pool (None: wait forever), as for the targets
        self.worker_timeout, self.store_path = worker_timeout, store_path
        self.progress, self.scratch = progress, scratch
        self._ex = self._client = self._cluster = self._pf = None

    def __enter__(self):
        return self.run

    def run(self, jobs: list[Job]) -> list[TargetResult]:
        if not jobs:
            return []
        if self.scheduler is None and self.workers == 1:
            return [TargetResult.coerce(self.prepared.evaluate(j)) for j in jobs]
        chunks = _chunks(jobs, self.workers, None)
        parts = self._dask(chunks) if self.scheduler is not None else self._pool(chunks)
        return [TargetResult.coerce(r) for part in parts for r in part]

    def _pool(self, chunks):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        if self._ex is None:
            method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            self._key = f"batch-{id(self)}"
            self._payload = None if method == "fork" else self.prepared.payload()
            _INHERITED.clear()
            _INHERITED[self._key] = self.prepared.evaluate
            self._ex = ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context(method),
                                           initializer=_worker_init, initargs=(_inherited_fds(), os.getpid()))
        futs = [self._ex.submit(_pool_chunk, self._key, self._payload, c) for c in chunks]
        from concurrent.futures import FIRST_COMPLETED, wait

        pending = set(futs)
        while pending:  # a stopped or hung worker ends the stage in one line, not never
            finished, pending = wait(pending, timeout=self.worker_timeout, return_when=FIRST_COMPLETED)
            if not finished:
                raise _stalled(self._ex, self.worker_timeout, self.store_path)
        return [f.result() for f in futs]

    def _dask(self, chunks):
        from distributed import Client, LocalCluster

        payload = self.prepared.payload()
        if self._client is None:
            if self.scheduler == "local":
                import logging

                import dask

                with dask.config.set({"temporary-directory": None if self.scratch is None else str(self.scratch)}), \
                        _sigint_ignored():
                    self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                                 dashboard_address=None, host="127.0.0.1",
                                                 silence_logs=logging.CRITICAL,
                                                 local_directory=None if self.scratch is None else str(self.scratch))
                self._client = Client(self._cluster)
            else:
                self._client = Client(self.scheduler, timeout="20s")
            _check_workers(self._client, payload, self.scheduler, 60.0)
            self._pf = self._client.submit(_dask_identity, payload, key=f"stiffopt-evaluator-{payload.key[:16]}",
                                           pure=False)
        futs = [self._client.submit(_dask_chunk, self._pf, c, pure=False) for c in chunks]
        return self._client.gather(futs)

    def __exit__(self, exc_type, *exc):
        if self._ex is not None:
            if exc_type is not None:
                procs = list((getattr(self._ex, "_processes", None) or {}).values())  # before shutdown forgets them
                self._ex.shutdown(wait=False, cancel_futures=True)
                _kill_pool(procs)
            else:
                self._ex.shutdown(wait=True)
            _INHERITED.clear()
        if self._client is not None:
            if exc_type is not None:
                _quiet_dask()
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        return False


def _capped_workers(workers: int | None, force: bool) -> int | None:
    """Refuse a worker count above the ``workers`` limit; cap one above the core count (with a
    warning) unless ``force``."""
    import warnings

    if workers is None:
        return None
    check("workers", workers, "--workers")
    cores = default_workers()
    if workers > cores and not force:
        warnings.warn(f"--workers {workers} is more than the {cores} cores available; using {cores} "
                      f"(--force-workers to use {workers})", stacklevel=3)
        return cores
    return workers


def _check_scheduler(scheduler: str | None) -> None:
    """A Dask scheduler address is ``local`` or ``tcp://HOST:PORT`` (checked before the store is
    created)."""
    if scheduler is None or scheduler == "local":
        return
    import re

    if not re.fullmatch(r"(tcp|tls|ucx|inproc|ws|wss)://[^\s/]+(:\d+)?/?|[^\s/:]+:\d+", scheduler):
        raise InputError(f"--scheduler {scheduler[:200]!r}: not a Dask scheduler address (give "
                         f"tcp://HOST:PORT of a running scheduler, or 'local')")


def _relative_inputs(inputs: dict[str, str], base_dir) -> dict[str, str]:
    """Input paths relative to the config's folder (or to the stiffopt package for bundled
    robots), so that a moved study folder still resumes."""
    out = {}
    roots = [(Path(stiffopt.__file__).resolve().parent, "<stiffopt>/"), (Path(base_dir).resolve(), "")]
    for k, v in inputs.items():
        key = k
        for root, prefix in roots:
            try:
                key = prefix + Path(k).relative_to(root).as_posix()
                break
            except ValueError:
                continue
        out[key] = v
    return out


@dataclass
class _Prepared:
    """The evaluator built once in the parent, and how to hand it to workers."""

    evaluate: Callable[[Job], dict]
    joint_names: list[str]
    _payload: "Payload | None" = None
    unchecked_links: list[str] = field(default_factory=list)  # links without collision geometry

    def payload(self) -> "Payload":
        """The evaluator pickled for other machines (built on first use)."""
        if self._payload is None:
            self._payload = Payload.of(self.evaluate)
        return self._payload


def _check_buildable(study: Study, evaluator: Factory) -> _Prepared:
    """Build the evaluator (robot, process, metrics and obstacles) once in the parent, so that a
    bad config fails before a store is created and workers need none of the config's files."""
    config = json.loads(study.config_json())
    if evaluator is optimise_evaluator:
        ctx = build.StudyContext.from_config(config, str(study.base_dir))
        return _Prepared(ctx.evaluate, list(ctx.robot.joint_names),
                         unchecked_links=list(ctx.robot.unchecked_links))
    names = build.joint_names(study.normalised(), str(study.base_dir))
    return _Prepared(evaluator(config, str(study.base_dir)), names)


def _execute(store, jobs, prepared: _Prepared, workers, scheduler, progress, chunk_size, total,
             already, on_results, *, transform=None, label: str = "targets",
             timing: "_Timing | None" = None) -> str:
    """Evaluate ``jobs`` on the chosen backend, committing results as they arrive. A Dask
    cluster is reached (and its workers checked) before the progress bar is drawn."""
    timing = timing or _Timing(WORKER_TIMEOUT, CONNECT_TIMEOUT)
    if scheduler is not None and jobs:
        payload = prepared.payload()
        with _dask_session(scheduler, workers, payload, Path(store.path).parent / ".dask-scratch",
                           timing.connect_timeout) as client:
            bar = _Progress(progress, total, already, label)
            with bar:
                _run_dask(client, _chunks(jobs, workers, chunk_size), payload,
                          _committer(store, bar, on_results, transform), timing.worker_timeout,
                          store.path)
        return "dask"
    bar = _Progress(progress, total, already, label)
    commit = _committer(store, bar, on_results, transform)
    with bar:
        if not jobs:
            return "none"
        if workers == 1:
            for c in _chunks(jobs, workers, chunk_size):
                commit([prepared.evaluate(j) for j in c])
            return "serial"
        # warm up in this process before forking: the first chunk (committed like any other)
        # loads the numba kernels and the evaluator's caches, which every forked worker inherits
        # instead of paying the start-up itself
        chunks = _chunks(jobs, workers, chunk_size)
        commit([prepared.evaluate(j) for j in chunks[0]])
        if len(chunks) > 1:
            _run_pool(chunks[1:], prepared, workers, commit, timing.worker_timeout, store.path)
        return "process-pool"


def _committer(store, bar, on_results, transform):
    """``commit(results)``: store a chunk's results (or merge seeded ones), advance the bar."""

    def commit(results: list) -> None:
        results = [TargetResult.coerce(r) for r in results]  # an evaluator may return JSON data
        if transform is not None:  # neighbour seeding: merge with the stored result
            for r in results:
                store.replace_seeded(transform(r))
        else:
            store.write_results(results)
        bar.advance(len(results))
        if on_results is not None:
            on_results(results)

    return commit


_INHERITED: dict[str, Callable[[Job], dict]] = {}  # set in the parent just before forking


def _pool_chunk(key: str, payload: "Payload | None", jobs: list[Job]) -> list[dict]:
    """A pool worker's task: the evaluator inherited from the parent (fork) or unpickled once."""
    ev = _INHERITED.get(key)
    if ev is None:
        ev = payload.evaluator() if payload is not None else None
        if ev is None:  # pragma: no cover - defensive
            raise RuntimeError("study worker started without its evaluator")
        _INHERITED.clear()
        _INHERITED[key] = ev
    return [ev(j) for j in jobs]


def _run_pool(chunks, prepared: _Prepared, workers, commit, worker_timeout: float | None = None,
              store_path: str | Path = STORE_NAME) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    # fork: workers start fast with the parent's imports, warm kernels and built evaluator; they
    # never touch the parent's store connection or progress bar. Elsewhere spawn (needs the usual
    # __main__ guard in scripts) and the evaluator travels pickled.
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    if method == "fork":
        try:
            _libc()
        except (OSError, AttributeError):  # pragma: no cover - not Linux
            pass
    key = f"pool-{id(prepared)}"
    payload = None if method == "fork" else prepared.payload()
    _INHERITED.clear()
    _INHERITED[key] = prepared.evaluate
    ex = ProcessPoolExecutor(max_workers=min(workers, len(chunks)), mp_context=mp.get_context(method),
                             initializer=_worker_init, initargs=(_inherited_fds(), os.getpid()))
    try:
        # the first submit forks every worker: hold Ctrl-C until they all exist (and ignore it),
        # so that an interrupt never leaves a half-registered worker behind
        with _sigint_deferred():
            pending = {ex.submit(_pool_chunk, key, payload, chunks[0])}
        pending |= {ex.submit(_pool_chunk, key, payload, c) for c in chunks[1:]}
        while pending:
            finished, pending = wait(pending, timeout=worker_timeout, return_when=FIRST_COMPLETED)
            if not finished:  # the progress deadline: no chunk finished for worker_timeout s
                raise _stalled(ex, worker_timeout, store_path)
            for f in finished:
                commit(f.result())
    except BaseException:
        procs = list((getattr(ex, "_processes", None) or {}).values())  # shutdown forgets them
        ex.shutdown(wait=False, cancel_futures=True)
        _kill_pool(procs)
        raise
    else:
        ex.shutdown(wait=True)
    finally:
        _INHERITED.clear()


class _sigint_deferred:
    """Defer Ctrl-C for a moment (main thread only): a SIGINT meanwhile is raised on exit.

    A handler swap, not a signal mask: the process has other (native) threads, to which the
    kernel would deliver a SIGINT that the main thread blocks."""

    def __enter__(self):
        import signal
        import threading

        self.hit = False
        self._on = threading.current_thread() is threading.main_thread()
        if self._on:
            self._old = signal.signal(signal.SIGINT, self._note)
        return self

    def _note(self, signum, frame) -> None:
        self.hit = True

    def __exit__(self, exc_type, *exc):
        import signal

        if self._on:
            signal.signal(signal.SIGINT, self._old)
            if self.hit and exc_type is None:
                raise KeyboardInterrupt
        return False


def _inherited_fds() -> tuple[int, ...]:
    return tuple(held_lock_fds())


def _worker_init(fds: tuple[int, ...], parent: int | None = None) -> None:
    """In a forked worker: drop the inherited run-lock descriptors, so that the lock dies with the
    parent even if a worker outlives it (e.g. the parent was SIGKILLed)."""
    import signal

    for fd in fds:
        try:
            os.close(fd)
        except OSError:
            pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is handled by the parent
    _die_with_parent(parent)


def _die_with_parent(parent: int | None = None) -> None:
    """Ask Linux to kill this worker when its parent dies (PR_SET_PDEATHSIG), so that a study
    killed with SIGKILL leaves no workers behind. ``parent``: the parent's pid taken before the
    fork (a parent that died before this call is noticed too). Elsewhere a no-op."""
    import signal

    try:
        libc = _libc()
        ppid = os.getppid() if parent is None else parent
        libc.prctl(1, int(signal.SIGKILL))  # 1 = PR_SET_PDEATHSIG
        if os.getppid() != ppid:  # the parent died before the request took effect
            os._exit(1)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


_LIBC: list = []


def _libc():
    """libc via ctypes, looked up once (in the parent, before forking: ``find_library`` runs
    ``ldconfig`` in a subprocess)."""
    if not _LIBC:
        import ctypes
        import ctypes.util

        _LIBC.append(ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True))
    return _LIBC[0]


def _kill_pool(procs) -> None:
    """Terminate and reap the pool's worker processes (taken before ``shutdown``, which
    forgets them); a stopped worker is killed."""
    for p in procs:
        try:
            p.terminate()
        except Exception:  # pragma: no cover - already gone
            pass
    for p in procs:  # reap them, so that none outlives this process even briefly
        try:
            p.join(timeout=2.0)
            if p.is_alive():  # a stopped (SIGSTOP) worker never handles SIGTERM: SIGKILL it
                p.kill()
                p.join(timeout=2.0)
        except Exception:  # pragma: no cover - already gone
            pass


_STATES = {"R": "running", "S": "sleeping", "D": "in uninterruptible I/O", "T": "stopped (SIGSTOP)",
           "t": "stopped by a debugger", "Z": "a zombie", "X": "dead"}


def _proc_state(pid: int) -> str:
    """``"stopped (SIGSTOP)"``, ``"running"``, ...: the Linux process state, or ``"gone"``."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            stat = fh.read().decode("ascii", "replace")
    except OSError:
        return "gone"
    state = stat.rsplit(")", 1)[-1].split()[:1]
    return _STATES.get(state[0], state[0]) if state else "unknown"


def _stalled(ex, timeout: float, store_path) -> Exception:
    """The one-line error of a pool whose workers finished nothing within ``timeout`` s."""
    pids = sorted((getattr(ex, "_processes", None) or {}).keys())
    states = [f"pid {pid} {_proc_state(pid)}" for pid in pids]
    return WorkerTimeoutError(
        f"no study worker finished a target within {timeout:g} s (workers: {', '.join(states) or 'none'}); "
        f"stopped; the finished targets are kept in {str(store_path)!r}: run the same command "
        f"again to resume (--worker-timeout SECONDS to allow slower targets)")


# ---------------------------------------------------------------------- Dask
@dataclass(frozen=True)
class Payload:
    """The evaluator of a study as it travels to Dask workers: pickled (cloudpickle) in the client,
    with the versions it was built with. The robot (its URDF parsed, collision meshes loaded as
    coal BVHs), joint compliances, process, metrics and obstacle meshes are all inside, so a worker
    needs no file of the client; it needs the same stiffopt (and Python) version, checked by
    :meth:`check` on the worker.

    Attributes:
        key: sha256 of ``data`` (workers cache the unpickled evaluator under it).
        data: the pickled ``evaluate(job) -> dict`` callable.
        stiffopt_version: the client's ``stiffopt.__version__``.
        python_version: the client's Python ``major.minor``.
    """

    key: str
    data: bytes
    stiffopt_version: str
    python_version: str

    @classmethod
    def of(cls, evaluate: Callable[[Job], dict]) -> "Payload":
        import hashlib

        import cloudpickle

        data = cloudpickle.dumps(evaluate)
        return cls(hashlib.sha256(data).hexdigest(), data, stiffopt.__version__, _python_version())

    def check(self, where: str = "this worker") -> None:
        """Refuse to run on another stiffopt or Python version than the client's.

        Raises:
            IncompatibleError: one line naming both versions.
        """
        mine = _worker_versions()
        if mine != (self.stiffopt_version, self.python_version):
            raise _mismatch(where, mine, self)

    def evaluator(self) -> Callable[[Job], dict]:
        import pickle

        return pickle.loads(self.data)


def _mismatch(where: str, versions: tuple, payload: Payload) -> Exception:
    return IncompatibleError(
        f"Dask worker {where} runs stiffopt {versions[0]} (Python {versions[1]}), the client stiffopt "
        f"{payload.stiffopt_version} (Python {payload.python_version}): install the client's "
        f"stiffopt version on every worker (see docs/study.md, 'Dask')")


def _python_version() -> str:
    import sys

    return f"{sys.version_info.major}.{sys.version_info.minor}"


def _worker_versions() -> tuple[str, str]:
    """(stiffopt version, Python major.minor) of this process, read at call time."""
    return str(stiffopt.__version__), _python_version()


_WORKER_EVALUATOR: dict[str, Callable[[Job], dict]] = {}  # on a Dask worker: the latest study's


def _dask_identity(payload: "Payload") -> "Payload":
    """The payload as a task result: the scheduler keeps the task (payload included), so if the
    worker holding the result dies, it is recomputed instead of lost."""
    return payload


def _dask_chunk(payload: "Payload", jobs: list[Job]) -> list[dict]:
    """A Dask worker's task: check the versions, unpickle the evaluator once per study, evaluate."""
    try:
        from distributed import get_worker

        where = get_worker().address
    except (ImportError, ValueError):  # pragma: no cover - not on a worker
        where = "this worker"
    payload.check(where)
    ev = _WORKER_EVALUATOR.get(payload.key)
    if ev is None:
        ev = payload.evaluator()
        _WORKER_EVALUATOR.clear()
        _WORKER_EVALUATOR[payload.key] = ev
    return [ev(j) for j in jobs]


def _check_workers(client, payload: Payload, scheduler: str, wait_s: float) -> None:
    """Wait for at least one worker and refuse the study if any worker runs another version."""
    try:
        client.wait_for_workers(1, timeout=wait_s)
    except (TimeoutError, OSError):
        raise InputError(f"--scheduler {scheduler!r}: no Dask worker connected within {wait_s:g} s "
                         "(start workers with 'dask worker tcp://HOST:PORT')") from None
    versions = client.run(_worker_versions)
    for addr, v in sorted(versions.items()):
        if tuple(v) != (payload.stiffopt_version, payload.python_version):
            raise _mismatch(addr, tuple(v), payload)


def _probe_scheduler(scheduler: str, timeout: float | None) -> None:
    """Reach ``scheduler`` within ``timeout`` s or raise one line naming it: a TCP connection
    (refused, unreachable or unknown host fail at once) and Dask's handshake (an HTTP server or
    any other service on the port does not answer it; Dask's own connect waits for that answer
    without a deadline).

    Raises:
        InputError: the address cannot be reached or is not a Dask scheduler.
    """
    import asyncio
    import socket
    import urllib.parse

    t = CONNECT_TIMEOUT if timeout is None else timeout

    def fail(why: str) -> InputError:
        return InputError(f"--scheduler {scheduler[:200]!r}: {why} (give tcp://HOST:PORT of a "
                          f"running Dask scheduler, or 'local')")

    address = scheduler if "://" in scheduler else "tcp://" + scheduler
    try:
        parts = urllib.parse.urlsplit(address)
        host, port = parts.hostname, parts.port
    except ValueError as exc:
        raise fail(f"not a Dask scheduler address ({str(exc).splitlines()[0][:100]})") from None
    if parts.scheme == "tcp":  # the TCP connection first: a closed port fails at once
        if not host or port is None:
            raise fail("not a Dask scheduler address (no host or no port)")
        if port == 0:
            raise fail("port 0 is not in 1..65535")
        try:
            socket.create_connection((host, port), timeout=t).close()
        except socket.timeout:
            raise fail(f"no TCP connection within {t:g} s") from None
        except OSError as exc:
            raise fail(f"cannot connect: {_os_reason_text(exc)}") from None

    from distributed.comm import connect

    async def handshake() -> None:
        comm = await connect(address, timeout=t)
        await comm.close()

    try:
        asyncio.run(asyncio.wait_for(handshake(), t))
    except (asyncio.TimeoutError, TimeoutError):
        raise fail(f"no Dask handshake within {t:g} s: the port is open but it is not a Dask "
                   f"scheduler (--connect-timeout to wait longer)") from None
    except (OSError, ValueError, TypeError, EOFError) as exc:
        msg = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else type(exc).__name__
        raise fail(f"not a Dask scheduler ({msg})") from None
    except Exception as exc:  # a garbled answer: distributed raises assorted errors while decoding
        raise fail(f"not a Dask scheduler (its answer is not Dask's: {type(exc).__name__})") from None


def _os_reason_text(exc: OSError) -> str:
    return os_reason(exc) if exc.strerror else (str(exc) or type(exc).__name__)


@contextlib.contextmanager
def _dask_session(scheduler: str, workers: int, payload: Payload, scratch: Path | None,
                  connect_timeout: float | None, wait_s: float = 60.0):
    """A Dask client connected to ``scheduler`` (or a new ``LocalCluster``) whose workers run
    the client's versions; closed (and the local cluster shut down) on exit."""
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler == "local":
        import logging

        import dask

        if scratch is not None:  # never followed into another folder
            refuse_symlink(scratch, "Dask scratch folder")
        # workers' scratch space (and its lock files) inside the results folder, not in /tmp;
        # the worker processes start with Ctrl-C ignored (SIG_IGN is inherited), so that Ctrl-C
        # reaches only this process, which shuts the cluster down (no worker tracebacks)
        with dask.config.set({"temporary-directory": None if scratch is None else str(scratch)}), \
                _sigint_ignored():
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, host="127.0.0.1",
                                   # the local cluster's own log lines (e.g. a worker's heartbeat
                                   # failing while Ctrl-C shuts the scheduler down) are not for the
                                   # user: task errors reach the client as exceptions
                                   silence_logs=logging.CRITICAL,
                                   local_directory=None if scratch is None else str(scratch))
        client = Client(cluster)
    else:
        _probe_scheduler(scheduler, connect_timeout)
        t = CONNECT_TIMEOUT if connect_timeout is None else connect_timeout
        try:
            client = Client(scheduler, timeout=f"{t}s")
        except (OSError, ValueError, TypeError) as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(f"--scheduler {scheduler!r}: cannot connect to a Dask scheduler: {msg} "
                             "(give tcp://HOST:PORT of a running scheduler, or 'local')") from None
    try:
        _check_workers(client, payload, scheduler, wait_s)
        yield client
    except KeyboardInterrupt:
        _quiet_dask()  # the shutdown after Ctrl-C logs connection errors: not for the user
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _run_dask(client, chunks, payload: Payload, commit, worker_timeout: float | None = None,
              store_path: str | Path = STORE_NAME) -> None:
    """Submit every chunk and commit the results as they arrive; no result within
    ``worker_timeout`` s stops the run (:class:`~stiffopt.errors.WorkerTimeoutError`)."""
    from distributed import as_completed

    futs = []
    try:
        # one task holds the evaluator; every chunk depends on it (sent once per worker)
        pf = client.submit(_dask_identity, payload, key=f"stiffopt-evaluator-{payload.key[:16]}",
                           pure=False)
        futs = [client.submit(_dask_chunk, pf, c, pure=False) for c in chunks]
        it = as_completed(futs)
        if worker_timeout is None:
            for fut in it:
                commit(fut.result())
            return
        deadline = time.monotonic() + worker_timeout
        while it.count():
            if it.has_ready():
                commit(next(it).result())
                deadline = time.monotonic() + worker_timeout
            elif time.monotonic() > deadline:
                raise _dask_stalled(client, worker_timeout, store_path)
            else:
                time.sleep(0.05)
    finally:
        for f in futs:
            f.cancel()


def _dask_stalled(client, timeout: float, store_path) -> Exception:
    try:
        busy = sorted(a for a, keys in client.processing().items() if keys)
    except Exception:  # the scheduler itself stopped answering
        busy = []
    who = ", ".join(busy[:4]) + (f" and {len(busy) - 4} more" if len(busy) > 4 else "") if busy else "none reported"
    return WorkerTimeoutError(
        f"no Dask worker finished a target within {timeout:g} s (workers with tasks: {who}); "
        f"stopped; the finished targets are kept in {str(store_path)!r}: run the same command "
        f"again to resume (--worker-timeout SECONDS to allow slower targets)")


def _quiet_dask() -> None:
    import logging

    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


class _sigint_ignored:
    """Ignore SIGINT while child processes are started (they inherit SIG_IGN); the main thread
    only (signals cannot be set elsewhere)."""

    def __enter__(self):
        import signal
        import threading

        self._old = None
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        return self

    def __exit__(self, *exc):
        import signal

        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False


class _Progress:
    """A rich progress bar with rate and ETA, or nothing."""

    def __init__(self, progress, total: int, already: int, label: str) -> None:
        self._p = None
        if progress:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            console = progress if isinstance(progress, Console) else Console(stderr=True)
            self._p = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                               TextColumn("{task.fields[rate]}"), TimeElapsedColumn(),
                               TextColumn("ETA"), TimeRemainingColumn(), console=console,
                               transient=False)
            self._task = self._p.add_task(label, total=total, completed=already, rate="")
            self._t0 = time.perf_counter()
            self._n = 0

    def __enter__(self):
        if self._p is not None:
            self._p.start()
        return self

    def __exit__(self, *exc):
        if self._p is not None:
            self._p.stop()
        return False

    def advance(self, k: int) -> None:
        if self._p is None:
            return
        self._n += k
        dt = time.perf_counter() - self._t0
        rate = f"{self._n / dt:.2f} targets/s" if dt > 0 else ""
        self._p.update(self._task, advance=k, rate=rate)
