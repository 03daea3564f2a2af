"""Rendering the report's figures, in parallel: each figure job (``(file name, caption, function,
args, kwargs)``, see :func:`stiffopt.study.report.figure_jobs`) is a pure function of the results
returning a matplotlib Figure, saved as PNG. With several cores, forked worker processes render
them side by side (they inherit the loaded results and the imported matplotlib, nothing is
pickled but the job index); the PNG files are the same as rendered one by one."""

from __future__ import annotations

import os
from pathlib import Path

from ..fileio import save_figure
from .runner import _die_with_parent, default_workers

__all__ = ["render_figures", "DPI"]

DPI = 110

_JOBS: list = []  # set in the parent just before forking
_DIR: list[Path] = []


def _save(job, out_dir: Path) -> str:
    name, _caption, fn, args, kw = job
    fig = fn(*args, **kw)
    # a temporary file renamed into place (a reader never sees half a picture; a link at the
    # name is replaced, never written through; a full disk is one OutputError)
    save_figure(fig, out_dir / name, dpi=DPI, owned=True)
    return name


def _render_index(i: int) -> str:
    return _save(_JOBS[i], _DIR[0])


def _init(parent: int) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is handled by the parent
    _die_with_parent(parent)


def render_figures(jobs: list, out_dir: str | Path, *, workers: int | None = None) -> list[str]:
    """Render and save every figure job into ``out_dir``; returns the file names in job order.

    ``workers``: processes (default: the cores available, at most one per job). Forked workers
    are used only where ``fork`` exists; otherwise (or with 1) the figures are rendered here.
    """
    import multiprocessing as mp

    out = Path(out_dir)
    n = min(len(jobs), workers or default_workers())
    if n <= 1 or "fork" not in mp.get_all_start_methods():
        return [_save(j, out) for j in jobs]
    from concurrent.futures import ProcessPoolExecutor

    # the most expensive figures first (the metric comparison imports scipy.stats and draws
    # every pair), so that the last one to finish is a cheap one
    order = sorted(range(len(jobs)), key=lambda i: jobs[i][0] != "metric_comparison.png")
    _JOBS[:] = jobs
    _DIR[:] = [out]
    ex = ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("fork"), initializer=_init,
                             initargs=(os.getpid(),))
    try:
        list(ex.map(_render_index, order))
    except BaseException:  # a failed figure or Ctrl-C: start no other figure, but let the ones
        # being drawn finish (a killed worker would leave its temporary file behind)
        ex.shutdown(wait=True, cancel_futures=True)
        for j in jobs:  # and, should one have died anyway, no temporary file stays
            for tmp in out.glob(f".{j[0]}.*.tmp*"):
                tmp.unlink(missing_ok=True)
        raise
    else:
        ex.shutdown(wait=True)
    finally:
        _JOBS.clear()
        _DIR.clear()
    return [j[0] for j in jobs]
