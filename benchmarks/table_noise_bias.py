"""The table of docs/identify.md: thesis' 90 %-line estimate vs the noise-corrected one on synthetic logs.

Run: ``python benchmarks/table_noise_bias.py [--seeds 5]``. For each noise level (multiples of the
generator's default torque noise 0.3 % of the limit and encoder noise 2 urad) and seed, the iiwa14
log of ``synthetic_log(seed)`` is identified; errors are relative to the log's true loading
compliance, over all 7 joints of all seeds. Not a timing benchmark (run_all.py skips it).
"""

from __future__ import annotations

import argparse

import numpy as np

import stiffopt
from stiffopt.identify.joint_logs import identify
from stiffopt.identify.synthetic_log import synthetic_log


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    r = stiffopt.load_robot("iiwa14")
    print("| noise (x default) | torque noise [% of limit] | encoder noise [urad] | thesis: mean error | "
          "thesis: mean abs error | corrected: mean error | corrected: mean abs error | estimated bias (mean) | "
          "corrected closer |")
    print("|---|---|---|---|---|---|---|---|---|")
    for mult in (0, 1, 2, 5, 10):
        a, b, bias = [], [], []
        for seed in range(args.seeds):
            s = synthetic_log(seed=seed, torque_noise=0.003 * mult, position_noise=2e-6 * mult)
            res = identify(s.to_load_log(), r)
            a.append(res.compliance / s.true_compliance - 1)
            b.append(res.compliance_noise_corrected / s.true_compliance - 1)
            bias.append(np.array([j.noise_bias for j in res.joints]) / s.true_compliance)
        a, b, bias = (np.array(x) * 100 for x in (a, b, bias))
        closer = np.mean(np.abs(b) < np.abs(a)) if mult else float("nan")
        print(f"| {mult} | {0.3 * mult:.1f} | {2 * mult} | {a.mean():+.2f} % | {np.abs(a).mean():.2f} % | "
              f"{b.mean():+.2f} % | {np.abs(b).mean():.2f} % | {bias.mean():+.2f} % | "
              + (f"{closer:.0%} |" if mult else "- |"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
