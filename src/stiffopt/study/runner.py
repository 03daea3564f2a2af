"""Running a study: local process pool (default) or Dask distributed, writing results as they come.

The parent process owns the store: it skips finished targets, sends the rest to workers in small
chunks, and commits every chunk's results in one small transaction as soon as it arrives. Workers
never touch the store. Results do not depend on the backend, the worker count or the order of
execution: each target's search seed is derived from the study seed and the target index
(:func:`stiffopt.study.evaluate.target_seed`), and each target is optimised independently.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


from ..errors import InputError
from .config import Study
from .evaluate import Factory, Job, factory_name, optimise_evaluator, run_chunk, target_seed
from .store import ResultsStore

__all__ = ["RunInfo", "run_study", "default_workers", "make_jobs"]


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


def make_jobs(study: Study, targets, indices: Iterable[int], q_seeds: dict[int, dict] | None = None
              ) -> list[Job]:
    """Jobs for the given target indices (pose, placement frame, per-target seed)."""
    q_seeds = q_seeds or {}
    seed = study.spec.seed
    jobs = []
    for i in indices:
        pl = targets.placements[int(targets.placement[i])]
        jobs.append(Job(target=int(i), T_base_target=targets.T_base_target[i].tolist(),
                        source=int(targets.source[i]), T_base_frame=pl.T_base_frame.tolist(),
                        seed=target_seed(seed, int(i)), q_seeds=q_seeds.get(int(i), {})))
    return jobs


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
    on_results: Callable[[list[dict]], None] | None = None,
    force_workers: bool = False,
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
        on_results: called in the parent with every committed chunk (tests use it to interrupt).
        force_workers: use ``workers`` even above the core count (default: warn and cap).

    Returns:
        a :class:`RunInfo`.

    Raises:
        StoreError: the store is locked, corrupt, foreign or from another config/version.
        ConfigError: the config yields no target.
    """
    import stiffopt

    version = stiffopt_version or stiffopt.__version__
    if workers is not None and workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    workers = _capped_workers(workers, force_workers)
    _check_scheduler(scheduler)
    from ..fileio import record_inputs

    with record_inputs() as inputs:  # every file the study reads, hashed (a change refuses resume)
        targets = study.targets()
        config_json = study.config_json()
        joint_names = _check_buildable(study, evaluator)
    with ResultsStore.open(out_dir, config_json=config_json, targets=targets.table(),
                           placements=targets.placements, stiffopt_version=version, new=new,
                           inputs=_relative_inputs(inputs, study.base_dir),
                           extra_meta={"metrics": study.metric_names, "joint_names": joint_names,
                                       "base_dir": str(study.base_dir)}
                           ) as store:
        done = store.finished()
        todo = [i for i in range(len(targets)) if i not in done]
        n_workers = workers or default_workers()
        jobs = make_jobs(study, targets, todo)
        t0 = time.perf_counter()
        backend = _execute(store, jobs, config_json, str(study.base_dir), evaluator, n_workers,
                           scheduler, progress, chunk_size, len(targets), len(done), on_results)
        elapsed = time.perf_counter() - t0
        info = RunInfo(Path(out_dir), len(targets), len(done), len(todo), elapsed, backend, n_workers,
                       config_sha256=store.meta.config_sha256)
        if study.spec.neighbour_seeding.enabled:
            from .seeding import neighbour_seeding

            info.seeding = neighbour_seeding(
                store, study, targets, lambda js, transform, label: _execute(
                    store, js, config_json, str(study.base_dir), evaluator, n_workers, scheduler,
                    progress, chunk_size, len(js), 0, on_results, transform=transform, label=label))
        return info


def _capped_workers(workers: int | None, force: bool) -> int | None:
    """Refuse a worker count above the ``workers`` limit; cap one above the core count (with a
    warning) unless ``force``."""
    import warnings

    from ..limits import check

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
    import stiffopt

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


def _check_buildable(study: Study, evaluator: Factory) -> list[str]:
    """Build robot, process, metrics and obstacles once in the parent, so that a bad config fails
    before a store is created; returns the robot's joint names."""
    from . import build

    if evaluator is optimise_evaluator:
        ctx = build.StudyContext.from_config(study.normalised(), str(study.base_dir))
        return list(ctx.robot.joint_names)
    return build.joint_names(study.normalised(), str(study.base_dir))


def _execute(store, jobs, config_json, base_dir, evaluator, workers, scheduler, progress, chunk_size,
             total, already, on_results, *, transform=None, label: str = "targets") -> str:
    """Evaluate ``jobs`` on the chosen backend, committing results as they arrive."""
    fname = factory_name(evaluator)
    chunks = _chunks(jobs, workers, chunk_size)
    bar = _Progress(progress, total, already, label)

    def commit(results: list[dict]) -> None:
        if transform is not None:  # neighbour seeding: merge with the stored result
            for r in results:
                store.replace_seeded(transform(r))
        else:
            store.write_results(results)
        bar.advance(len(results))
        if on_results is not None:
            on_results(results)

    with bar:
        if not chunks:
            return "none"
        if scheduler is not None:
            _run_dask(chunks, fname, config_json, base_dir, scheduler, workers, commit,
                      scratch=Path(store.path).parent / ".dask-scratch")
            return "dask"
        if workers == 1:
            for c in chunks:
                commit(run_chunk(fname, config_json, base_dir, c))
            return "serial"
        _run_pool(chunks, fname, config_json, base_dir, workers, commit)
        return "process-pool"


def _run_pool(chunks, fname, config_json, base_dir, workers, commit) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    # fork: workers start fast with the parent's imports; they never touch the parent's store
    # connection or progress bar. Elsewhere spawn (needs the usual __main__ guard in scripts).
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    ex = ProcessPoolExecutor(max_workers=min(workers, len(chunks)), mp_context=mp.get_context(method),
                             initializer=_worker_init, initargs=(_inherited_fds(),))
    try:
        pending = {ex.submit(run_chunk, fname, config_json, base_dir, c) for c in chunks}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                commit(f.result())
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        _kill_pool(ex)
        raise
    else:
        ex.shutdown(wait=True)


def _inherited_fds() -> tuple[int, ...]:
    from .store import held_lock_fds

    return tuple(held_lock_fds())


def _worker_init(fds: tuple[int, ...]) -> None:
    """In a forked worker: drop the inherited run-lock descriptors, so that the lock dies with the
    parent even if a worker outlives it (e.g. the parent was SIGKILLed)."""
    import signal

    for fd in fds:
        try:
            os.close(fd)
        except OSError:
            pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is handled by the parent
    _die_with_parent()


def _die_with_parent() -> None:
    """Ask Linux to kill this worker when its parent dies (PR_SET_PDEATHSIG), so that a study
    killed with SIGKILL leaves no workers behind. Elsewhere a no-op."""
    import signal

    try:
        import ctypes
        import ctypes.util

        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        ppid = os.getppid()
        libc.prctl(1, int(signal.SIGKILL))  # 1 = PR_SET_PDEATHSIG
        if os.getppid() != ppid:  # the parent died before the request took effect
            os._exit(1)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


def _kill_pool(ex) -> None:
    for p in list((getattr(ex, "_processes", None) or {}).values()):
        try:
            p.terminate()
        except Exception:  # pragma: no cover - already gone
            pass


def _run_dask(chunks, fname, config_json, base_dir, scheduler, workers, commit, scratch=None) -> None:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler == "local":
        import logging

        import dask

        # workers' scratch space (and its lock files) inside the results folder, not in /tmp;
        # the worker processes start with Ctrl-C ignored (SIG_IGN is inherited), so that Ctrl-C
        # reaches only this process, which shuts the cluster down (no worker tracebacks)
        with dask.config.set({"temporary-directory": None if scratch is None else str(scratch)}), \
                _sigint_ignored():
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, host="127.0.0.1",
                                   silence_logs=logging.ERROR,
                                   local_directory=None if scratch is None else str(scratch))
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, ValueError, TypeError) as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(f"--scheduler {scheduler!r}: cannot connect to a Dask scheduler: {msg} "
                             "(give tcp://HOST:PORT of a running scheduler, or 'local')") from None
    try:
        futs = [client.submit(run_chunk, fname, config_json, base_dir, c, pure=False) for c in chunks]
        for fut in as_completed(futs):
            commit(fut.result())
    except KeyboardInterrupt:
        _quiet_dask()  # the shutdown after Ctrl-C logs connection errors: not for the user
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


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
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeElapsedColumn, TimeRemainingColumn)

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
