"""Benchmark of the study runner and report: ``python benchmarks/bench_study.py [--quick] [--no-dask]``.

Targets per second fully optimised (every metric of ``examples/drilling.yaml`` per target,
strokes and collision checks included, neighbour seeding off; a coarser placement grid than the
main job's, printed), timed in the same run on:

* serial: one process (the baseline of the ratios);
* a 2-worker process pool (``--workers 2``; the evaluator and the kernels are loaded in the
  parent before the workers fork);
* a real Dask cluster on 127.0.0.1: a ``dask scheduler`` and 1, then 2, ``dask worker``
  processes started in their own folders (tests/dask_cluster.py), the study travelling pickled
  with the job. Workers are warmed first (``stiffopt._kernels.warmup`` on each), so these are
  steady-state rates like the others; connecting and the version check are included.

Then the report of the serial run (``write_report``): serial rendering (``workers=1``, the
baseline) against parallel rendering (2 processes). The stores of all runs must be identical and
the report files byte-identical (both checked; exit 1 otherwise).
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))  # the real-cluster helper
EXAMPLE = HERE.parent / "examples" / "drilling.yaml"
QUICK = "--quick" in sys.argv
DASK = "--no-dask" not in sys.argv


def _rows(out: Path) -> list:
    con = sqlite3.connect(out / "results.sqlite")
    rows = con.execute("SELECT target, data FROM results ORDER BY target").fetchall()
    con.close()
    return [(t, json.loads(d)) for t, d in rows]


def _cpu() -> float:
    """CPU time of this process and its reaped children, s."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _digests(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def main() -> int:
    import stiffopt
    from stiffopt.study import load_results, run_study, study_from_dict, write_report

    data = yaml.safe_load(EXAMPLE.read_text())
    data["neighbour_seeding"] = {"enabled": False}
    step = 0.5 if QUICK else 0.25
    pos = data["targets"][0]["positions"]
    pos["x"]["step"] = pos["y"]["step"] = step
    study = study_from_dict(data, base_dir=EXAMPLE.parent, name="drilling (benchmark)")
    n = len(study.targets())
    print(f"stiffopt {stiffopt.__version__}: study benchmark{' (quick)' if QUICK else ''}: {n} targets x "
          f"{len(study.metric_names)} metrics (compare: {study.spec.compare}, strokes), examples/drilling.yaml "
          f"with a {step} m placement grid (the main job: 0.125 m, 1320 targets), neighbour seeding off")
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} cores "
          f"(other processes share the machine: wall-clock ratios are bounded by the cores left to us; "
          f"'cpu' is the CPU time our processes used)")
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        warm = study_from_dict({**data, "targets": [{**data["targets"][0],
                                                     "positions": {**pos, "x": [0.5], "y": [0.0]}}]},
                               base_dir=EXAMPLE.parent)
        run_study(warm, tmp / "warm", workers=1, progress=False)  # kernels loaded, models read
        rates: dict[str, float] = {}
        outs: list[Path] = []

        def timed(label: str, out: Path, cluster=None, **kw) -> None:
            c0 = _cpu() if cluster is None else cluster_cpu(cluster)
            info = run_study(study, out, progress=False, **kw)
            cpu = (_cpu() if cluster is None else cluster_cpu(cluster)) - c0
            rates[label] = n / info.elapsed
            outs.append(out)
            base = rates.get("serial (1 process)")
            ratio = "1.00x (baseline)" if label.startswith("serial") else f"{rates[label] / base:5.2f}x serial"
            print(f"{label:<26s} {rates[label]:7.2f} targets/s  {ratio:>16s}   ({info.elapsed:6.1f} s wall for "
                  f"{n} targets; cpu {cpu:6.1f} s = {cpu / info.elapsed:4.2f} cores busy, "
                  f"{n / cpu:6.2f} targets per cpu-s)", flush=True)

        def cluster_cpu(cluster) -> float:  # the workers' processes (the nanny's children)
            with cluster.client() as c:
                return sum(c.run(_cpu).values())

        timed("serial (1 process)", tmp / "serial", workers=1)
        timed("process pool, 2 workers", tmp / "pool", workers=2)
        if DASK:
            from dask_cluster import DaskCluster

            from stiffopt._kernels import warmup

            for k in (1, 2):
                with DaskCluster(tmp / f"cluster{k}", workers=k, deadline=1800) as cluster:
                    with cluster.client() as c:
                        c.run(warmup)
                    timed(f"Dask cluster, {k} worker{'s' if k > 1 else ''}", tmp / f"dask{k}", cluster,
                          scheduler=cluster.address)
        ref = _rows(outs[0])
        same = all(_rows(o) == ref for o in outs[1:])
        ok &= same
        if "process pool, 2 workers" in rates:
            print(f"scaling: pool 2 workers / serial {rates['process pool, 2 workers'] / rates['serial (1 process)']:.2f}x"
                  + (f", Dask 2 workers / 1 worker {rates['Dask cluster, 2 workers'] / rates['Dask cluster, 1 worker']:.2f}x"
                     if DASK else "") + f"   identical results: {same}")

        res = load_results(tmp / "serial")
        times = {}
        for w in (1, 2):
            t0 = time.perf_counter()
            write_report(res, tmp / f"report{w}", workers=w)
            times[w] = time.perf_counter() - t0
        same_rep = _digests(tmp / "report1") == _digests(tmp / "report2")
        ok &= same_rep
        nfig = len([p for p in (tmp / "report1").iterdir() if p.suffix == ".png"])
        print(f"report ({nfig} figures): serial rendering {times[1]:5.2f} s (baseline), 2 processes "
              f"{times[2]:5.2f} s: {times[1] / times[2]:.2f}x   identical files: {same_rep}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
