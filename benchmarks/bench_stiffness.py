"""Cost of the extended stiffness model (links, tool, base; thesis 7.8) against VJM, in the same run.

For each stage (compliance ``C_x``, deflection, the fused tolerance metric ``q -> m`` and its
expected value ``E[m^2]``) it prints VJM's and ExtendedVJM's per-configuration cost and their ratio,
then the extended model's compiled path against its numpy reference (the test oracle). The robot is
the iiwa14 with a 0.2 m tool; the extended model has a beam on every link, a tool and a base
compliance (9 elements besides the 7 joints).

Run: ``python benchmarks/bench_stiffness.py [--n 100000] [--oracle-n 2000]``
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time  # noqa: E402

import stiffopt  # noqa: E402
from stiffopt import batch, kinematics as kin  # noqa: E402
from stiffopt.stiffness import ExtendedVJM  # noqa: E402
from stiffopt.stiffness.extended import compliance_numpy  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000, help="configurations per timed call")
    ap.add_argument("--oracle-n", type=int, default=2000, help="configurations for the numpy reference")
    args, _ = ap.parse_known_args()  # run_all.py passes its own options to every benchmark

    T_flange_tcp = np.eye(4)
    T_flange_tcp[2, 3] = 0.20
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        vjm = stiffopt.load_robot("iiwa14", tool=T_flange_tcp)
    beam = {"beam": {"section": {"type": "circle", "outer_diameter": 0.14, "inner_diameter": 0.11},
                     "E": 70e9, "G": 26e9, "shear": True}}
    model = ExtendedVJM(links={f"iiwa_link_{k}": beam for k in range(1, 8)},
                        tool={"diagonal": [3e-7, 3e-7, 5e-8, 2e-6, 2e-6, 1e-6]},
                        base={"diagonal": [1e-9, 1e-9, 1e-9, 5e-9, 5e-9, 5e-9], "xyz": [0.0, 0.0, -0.05]})
    ext = vjm.with_stiffness_model(model)
    rng = np.random.default_rng(0)
    q = vjm.lower + (vjm.upper - vjm.lower) * rng.random((args.n, vjm.n))
    qo = q[: args.oracle_n]
    from stiffopt.process import tolerance

    T_tol = tolerance.cylinder(0.5e-3, 5e-3).matrix  # thesis C.17, TCP axes
    F = np.array([0.0, 0.0, -50.0, 0.0, 0.0, 0.0])
    S = np.diag([0.0, 0.0, 25.0, 0.0, 0.0, 0.0])

    stages = [
        ("compliance C_x (TCP axes)", lambda r, x: r.compliance(x, axes="tcp", check=False)),
        ("deflection dX = C_x F", lambda r, x: r.deflection(x, F, axes="tcp", check=False)),
        ("tolerance metric m (q -> m)", lambda r, x: batch.tolerance_metric(r, x, T_tol, F)),
        ("expected value E[m^2] (C.25)", lambda r, x: batch.expected_tolerance(r, x, T_tol, F, S)),
    ]
    for _, fn in stages:  # compile (or load the disk cache) before timing
        fn(vjm, q[:10])
        fn(ext, q[:10])
    print(f"stiffopt {stiffopt.__version__}, compiled kernels: {kin.use_compiled()}, {args.n} configurations, "
          f"iiwa14 + 0.2 m tool; extended: {model.bind(ext).frame.size} elements besides the 7 joints")
    for name, fn in stages:
        tv = best_time(lambda: fn(vjm, q), 3) / args.n * 1e6
        te = best_time(lambda: fn(ext, q), 3) / args.n * 1e6
        print(f"{name:<32s} VJM {tv:8.4f} us/cfg   extended {te:8.4f} us/cfg   extended/VJM {te / tv:6.2f}x")
    tn = best_time(lambda: compliance_numpy(ext.chain, ext.joint_compliance, model.bind(ext), qo, True), 2)
    tc = best_time(lambda: ext.compliance(q, axes="tcp", check=False), 3)
    print(f"extended C_x: numpy reference {tn / len(qo) * 1e6:8.3f} us/cfg   compiled {tc / args.n * 1e6:8.4f} "
          f"us/cfg   speed-up {tn / len(qo) / (tc / args.n):7.1f}x")
    Cn = compliance_numpy(ext.chain, ext.joint_compliance, model.bind(ext), qo, True)
    Cc = ext.compliance(qo, axes="tcp", check=False)
    print(f"max |compiled - numpy reference| / max |C_x|: {np.abs(Cc - Cn).max() / np.abs(Cn).max():.1e}; "
          f"links, tool and base add {np.median(np.linalg.norm(Cc - vjm.compliance(qo, axes='tcp', check=False), axis=(1, 2)) / np.linalg.norm(Cc, axis=(1, 2))) * 100:.2g} % "
          "to |C_x| (median)")


if __name__ == "__main__":
    main()
