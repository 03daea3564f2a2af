"""An independent misplacement test of a study's recommendation (issue 22, "Must show"):

    python scripts/check_recommendation.py OUT [--n 20] [--xyz 0.005] [--rpy-deg 1.0]
        [--reference PLACEMENT] [--seed 2026] [--workers 2]

For the recommended placement (``OUT/report/recommended.json``) and a reference placement known to
be robustly good (default: the issue's placement 28, "vertical (drill +x)" at (-0.125, 0.5)), draws
``--n`` random misplacements, uniform and independent in ``+-xyz`` m along and ``+-rpy-deg`` deg
about each base axis (numpy's generator with ``--seed``: not the study's Latin hypercube, not its
seed), moves the vice frame and its holes by each, and re-optimises every hole **with the study's
own search settings** (``search:`` of the stored config: all its starts and refinement, its margins
as constraints, no warm start, the primary metric only). Prints per sample the worst hole, then
the verdict: PASS when every sample of the recommendation is reachable and within tolerance
(m <= 1), every optimum keeps the search's margins, and its worst sample is not worse than the
reference's (within 5 %). Exit 0 on PASS, 1 otherwise. Nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--xyz", type=float, default=0.005)
    ap.add_argument("--rpy-deg", type=float, default=1.0)
    ap.add_argument("--reference", type=int, default=28)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()

    from stiffopt.study import load_results
    from stiffopt.study.build import StudyContext
    from stiffopt.study.evaluate import Job
    from stiffopt.study.recommend import required_margins
    from stiffopt.study.robust import misplaced
    from stiffopt.study.runner import _Prepared, batch_backend

    out = Path(a.out)
    res = load_results(out)
    rec = json.loads((out / "report" / "recommended.json").read_text())
    ctx = StudyContext.from_config(res.meta.config, str(res.meta.extra.get("base_dir") or "."))
    ctx.metrics, ctx.metric_names = ctx.metrics[:1], ctx.metric_names[:1]  # the primary metric only
    need = required_margins(res.meta.config)
    rng = np.random.default_rng(a.seed)
    D = rng.uniform(-1, 1, (a.n, 6)) * np.array([a.xyz] * 3 + [np.radians(a.rpy_deg)] * 3)
    pl = {p["placement"]: p for p in res.placements}

    def test(p: int, run) -> tuple[list[float], bool, dict]:
        T0 = np.asarray(pl[p]["T_base_frame"], float)
        holes = np.flatnonzero(res.placement == p)
        jobs, where = [], []
        for k, d in enumerate(D):
            T1 = misplaced(T0, d)
            for t in holes:
                T = T1 @ np.linalg.inv(T0) @ res.T_base_target[t]
                jobs.append(Job(len(jobs), T.tolist(), int(pl[p]["source"]), T1.tolist(),
                                int(rng.integers(0, 2**31))))
                where.append(k)
        results = run(jobs)
        worst = [-np.inf] * len(D)
        mins: dict[str, float] = {}
        for k, r in zip(where, results):
            m = r["metrics"][res.primary]
            v = float(m["best"]) if m["reached"] else np.inf
            worst[k] = max(worst[k], v)
            for name, x in (m.get("margins") or {}).items():
                mins[name] = min(mins.get(name, np.inf), float(x))
        kept = all(mins.get(k, np.inf) >= v - 1e-9 for k, v in need.items())
        return worst, kept, mins

    prepared = _Prepared(ctx.evaluate, list(ctx.robot.joint_names))
    with batch_backend(prepared, a.workers, None) as run:
        p_rec = int(rec["placement"])
        w_rec, kept, mins = test(p_rec, run)
        w_ref, _, _ = test(a.reference, run) if a.reference != p_rec else (w_rec, kept, mins)
    print(f"recommended placement {p_rec} ({rec['orientation_name']} at x={rec['xyz'][0]:.3f} "
          f"y={rec['xyz'][1]:.3f} m), reference {a.reference} ({pl[a.reference]['orientation_name']} at "
          f"x={pl[a.reference]['xyz'][0]:.3f} y={pl[a.reference]['xyz'][1]:.3f} m); {a.n} misplacements "
          f"uniform in +-{a.xyz * 1e3:g} mm / +-{a.rpy_deg:g} deg per base axis (seed {a.seed}), every hole "
          f"re-optimised with the study's search settings")
    print("sample  dx dy dz [mm]          droll dpitch dyaw [deg]   worst m (recommended)  worst m (reference)")
    for k, d in enumerate(D):
        print(f"{k:4d}  {d[0]*1e3:6.2f} {d[1]*1e3:6.2f} {d[2]*1e3:6.2f}   {np.degrees(d[3]):6.3f} "
              f"{np.degrees(d[4]):6.3f} {np.degrees(d[5]):6.3f}   {w_rec[k]:10.4g}            {w_ref[k]:10.4g}")
    within = all(np.isfinite(w) and w <= 1.0 for w in w_rec)
    not_worse = max(w_rec) <= 1.05 * max(w_ref)
    print(f"recommended: worst {max(w_rec):.4g}, best {min(w_rec):.4g}, {sum(w <= 1 for w in w_rec)} of {a.n} "
          f"within; reference: worst {max(w_ref):.4g}, best {min(w_ref):.4g}")
    print("smallest margins over every optimum: " + ", ".join(
        f"{k} {np.degrees(v):.2f} deg" if k == "joint_limit" else f"{k} {v:.4g}" for k, v in mins.items())
        + f" (required: joint_limit {np.degrees(need['joint_limit']):.2f} deg, singularity "
          f"{need['singularity']:g}, clearance {need['clearance']:g} m)")
    ok = within and kept and not_worse
    print(f"{'PASS' if ok else 'FAIL'}: every sample within {within}; margins kept {kept}; not worse than "
          f"the reference (5 %) {not_worse}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
