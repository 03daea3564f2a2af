"""Report figures rendered by forked worker processes are the same files as rendered one by one,
every figure job is written, and a failing figure fails the report (no silent gaps)."""

import hashlib

import pytest

from stiffopt.study import load_results, run_study, study_from_dict, write_report
from stiffopt.study._render import render_figures
from stiffopt.study.evaluate import synthetic_evaluator
from stiffopt.study.report import figure_jobs

CFG = {
    "name": "render test",
    "seed": 2,
    "process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                "wrench": {"type": "fixed", "force": [0, 0, -50]}},
    "metrics": ["tolerance", "axial_compliance", "translational_isometry"],
    "targets": [{"type": "workpiece", "holes": {"count": 2, "spacing": 0.01},
                 "positions": {"x": {"start": 0.2, "stop": 1.0, "step": 0.2}, "y": [0.0, 0.4]},
                 "orientations": [{"name": "horizontal", "xyz": [0, 0, 0.1]},
                                  {"name": "vertical", "rpy": [1.5707963267948966, 0, 0], "xyz": [0, 0, 0.15]}]}],
}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("render")
    run_study(study_from_dict(CFG), out, workers=1, evaluator=synthetic_evaluator, progress=False)
    return load_results(out)


def _digests(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_parallel_rendering_writes_the_same_files_as_serial(results, tmp_path):
    serial = write_report(results, tmp_path / "serial", workers=1).parent
    parallel = write_report(results, tmp_path / "parallel", workers=3).parent
    a, b = _digests(serial), _digests(parallel)
    pngs = [n for n in a if n.endswith(".png")]
    assert len(pngs) == len(figure_jobs(results)) + ("recommended_pose.png" in a) >= 5
    assert a == b  # every PNG, index.html, JSON: byte for byte
    assert not [n for n in b if n.startswith(".") and n != ".stiffopt-files.json"]  # no temporary file left


def _boom(*_a, **_k):
    raise RuntimeError("figure failed")


def test_a_failing_figure_fails_the_report(results, tmp_path):
    jobs = figure_jobs(results)[:2] + [("broken.png", "broken", _boom, (), {})]
    with pytest.raises(RuntimeError, match="figure failed"):
        render_figures(jobs, tmp_path, workers=2)
    with pytest.raises(RuntimeError, match="figure failed"):
        render_figures(jobs, tmp_path, workers=1)
    assert not (tmp_path / "broken.png").exists()


def test_spearman_rho_equals_scipy_with_ties_and_nans():
    import numpy as np
    from scipy import stats

    from stiffopt.figures.study_maps import spearman_rho

    rng = np.random.default_rng(4)
    for n in (3, 4, 17, 200):
        for ties in (False, True):
            a, b = rng.normal(size=n), rng.normal(size=n) + 0.5 * rng.normal(size=n)
            if ties:
                a, b = np.round(a, 0), np.round(b * 2, 0)
            b[0] = np.nan if n > 3 else b[0]
            ok = np.isfinite(a) & np.isfinite(b)
            if ok.sum() < 3 or np.ptp(a[ok]) == 0 or np.ptp(b[ok]) == 0:
                assert np.isnan(spearman_rho(a, b))
                continue
            assert spearman_rho(a, b) == pytest.approx(stats.spearmanr(a[ok], b[ok]).statistic, abs=1e-12)
    assert spearman_rho(np.arange(5.0), -np.arange(5.0) ** 3) == pytest.approx(-1.0, abs=1e-15)
    assert np.isnan(spearman_rho(np.ones(5), np.arange(5.0)))
