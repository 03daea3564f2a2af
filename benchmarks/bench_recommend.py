"""The main job end to end before and after the robust recommendation (issue 22), and the
refinement's gain: ``python benchmarks/bench_recommend.py BEFORE_SRC [--workers N]``.

``BEFORE_SRC``: the ``src`` folder of a checkout of the code before (e.g. ``git archive 2ef5534 |
tar -x -C /tmp/before`` -> ``/tmp/before/src``; run its ``stiffopt warmup`` once first, so that
neither side compiles numba kernels inside the timing). Both runs are ``stiffopt study
examples/drilling.yaml --out DIR --new``, each side with its own checkout's example file (the
main job as it was, and as it is), one after the other in the same run, each in a fresh process;
printed: wall time of each, the ratio after/before,
the CPU time of each (the run and its worker processes: the ratio that does not move with the
load of a shared machine), the robust stage's own time (printed by the after run) and the
placement refinement's gain over the best grid cell (``report/recommended.json``), and the load
average beside the figures. The issue allows the robust stage at most 1.5x (after / before).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
EXAMPLE = ROOT / "examples" / "drilling.yaml"
CPU: list[float] = []  # CPU time (user + system) of each run with its worker processes, s


def _run(src: Path, out: Path, workers: str | None, example: Path | None = None, new: bool = True
         ) -> tuple[float, str]:
    env = {**os.environ, "PYTHONPATH": str(src)}
    example = example or src.parent / "examples" / "drilling.yaml"  # each side's own main job
    cmd = [sys.executable, "-c", "from stiffopt.cli import run; run()", "study", str(example),
           "--out", str(out), "--no-progress"] + (["--new"] if new else []) + (["--workers", workers] if workers else [])
    import resource

    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.append(c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime)  # the run and its workers
    if p.returncode != 0:
        sys.exit(f"{cmd} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return dt, p.stdout


def main() -> None:
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    before_src = Path(sys.argv[1]).resolve()
    workers = sys.argv[sys.argv.index("--workers") + 1] if "--workers" in sys.argv else None
    tmp = Path(tempfile.mkdtemp(prefix="bench_recommend_"))
    load0 = os.getloadavg()
    t_before, _ = _run(before_src, tmp / "before", workers)
    t_after, log = _run(ROOT / "src", tmp / "after", workers)
    stage = next((ln.strip() for ln in log.splitlines() if ln.startswith("recommendation stage")), "")
    # the refinement: the same study with refine_placement on, resumed from the after run's store
    import yaml

    cfg = yaml.safe_load(EXAMPLE.read_text())
    cfg["refine_placement"] = {**(cfg.get("refine_placement") or {}), "enabled": True}
    refine_yaml = tmp / "drilling_refine.yaml"
    refine_yaml.write_text(yaml.safe_dump(cfg, sort_keys=False))
    t_refine, _ = _run(ROOT / "src", tmp / "after", workers, example=refine_yaml, new=False)
    load1 = os.getloadavg()
    rec = json.loads((tmp / "after" / "report" / "recommended.json").read_text())  # with the refinement
    old = json.loads((tmp / "before" / "report" / "recommended.json").read_text())
    print(f"main job end to end (examples/drilling.yaml, workers {workers or 'all'}; load average "
          f"{load0[0]:.2f} before, {load1[0]:.2f} after)")
    print(f"  before ({before_src}): {t_before:7.1f} s   recommends {old['placement']} "
          f"({old['orientation_name']}), m = {old['value']:.4g}")
    print(f"  after  ({ROOT / 'src'}): {t_after:7.1f} s   recommends {rec['placement']} "
          f"({rec['orientation_name']}), m = {rec['value']:.4g}, robust {rec['robust_value']:.4g} "
          f"(p95 {rec['p95']:.4g}, {rec['n_within']}/{rec['n_samples']} within), robust_within "
          f"{rec['robust_within']}")
    print(f"  ratio after / before: wall {t_after / t_before:.2f}, CPU time {CPU[1] / CPU[0]:.2f} "
          f"({CPU[0]:.1f} s -> {CPU[1]:.1f} s; CPU time is the figure that does not move with the "
          f"other users' load) (allowed: 1.5)")
    print(f"  after: {stage}")
    print(f"  refinement run (refine_placement.enabled: true, resumed from the after store): wall "
          f"{t_refine:.1f} s, CPU time {CPU[2]:.1f} s = {CPU[2] / CPU[0]:.2f} x the before run's")
    rf = rec.get("refined") or {}
    b = rf.get("best")
    if b:
        print(f"  refinement ({rf['method']}): cell {b['placement']} grid robust {b['grid_robust_value']:.4g} "
              f"-> refined {b['robust_value']:.4g} (gain {b['gain']:.4g}, x{b['gain_ratio']:.3f}; "
              f"moved {b['dxyz'][0] * 1e3:.1f}, {b['dxyz'][1] * 1e3:.1f}, {b['dxyz'][2] * 1e3:.1f} mm, "
              f"yaw {b['dyaw_deg']:.2f} deg; {b['evaluations']} evaluations)")
        print(f"  refinement's gain over the best grid cell ({rf['best_grid_placement']}, robust "
              f"{rf['best_grid_robust_value']:.4g}): {rf['gain_over_best_grid']:.4g} "
              f"(x{rf['gain_ratio_over_best_grid']:.3f})")
        for c in rf["cells"]:
            print(f"    cell {c['placement']}: {c['grid_robust_value']:.4g} -> {c['robust_value']:.4g}")
    tr = rec.get("margin_tradeoff")
    if tr:
        print(f"  margins trade-off at {rec['placement']}: best m {tr['with_margins']['value']:.4g} with the "
              f"margins, {tr['without_margins']['value']:.4g} without")
    print(f"  folders: {tmp}")


if __name__ == "__main__":
    main()
