"""``stiffopt warmup``: compile (or load from the disk cache) every compiled kernel ahead of use."""

from __future__ import annotations

import sys
import time

from .. import kinematics as kin
from ._app import app


@app.command("warmup")
def warmup_cmd() -> None:
    """Compile every numba kernel once and store it in the kernel cache, so the first study or
    batch run after an install starts at once (setup scripts call this after ``pip install``).
    Prints what was compiled (or that everything was cached) and the time taken, s."""
    if not kin.use_compiled():
        print("compiled kernels are off (numba missing or STIFFOPT_NO_NUMBA set): nothing to warm up")
        return
    t0 = time.perf_counter()
    K = kin.kernels()  # numba: imported here; every family's kernels (_kernels.FAMILIES)

    def progress(i: int, total: int, name: str) -> None:
        print(f"[{i + 1}/{total}] {name}", file=sys.stderr, flush=True)

    compiled = K.warmup(progress)
    dt = time.perf_counter() - t0
    if compiled:
        print(f"compiled {len(compiled)} kernels in {dt:.1f} s; later runs load them from the cache")
    else:
        print(f"all kernels were cached; loaded in {dt:.1f} s")
