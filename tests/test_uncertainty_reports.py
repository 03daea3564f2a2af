"""The identification covariance carried into ``stiffopt optimise`` and studies: P(within) (C.24) and
E[m^2] (C.25) of the reported configurations with the compliance uncertainty, next to the nominal
(issue 26, item 6). References: ``with_compliance_uncertainty`` called directly on the reported
configuration, the nominal metrics, and for a fixed wrench a brute-force Monte Carlo over the
compliances (the deflection from per-joint unit compliances, not from the metric code)."""

import contextlib
import csv
import io
import json

import numpy as np
import pytest
import yaml

import stiffopt
from stiffopt.cli import main
from stiffopt.metrics import get_metric
from stiffopt.metrics.uncertainty import (
    compliance_uncertainty,
    with_compliance_uncertainty,
)
from stiffopt.process import Process
from stiffopt.robot import write_compliance_file

GAUSS = {"tolerance": {"type": "cylinder", "radius": 1.0e-3, "length": 5.0e-3},
         "wrench": {"type": "gaussian", "mean": [0, 0, -50, 0, 0, 0], "std": [10, 10, 15, 0.5, 0.5, 0.5]}}
FIXED = {"tolerance": {"type": "cylinder", "radius": 0.8e-3, "length": 5.0e-3},
         "wrench": {"type": "fixed", "force": [0, 0, -50], "moment": [0, 0, 0]}}


def _cov(rel: float) -> np.ndarray:
    """A correlated covariance of the bundled iiwa14's compliances, ``rel`` standard deviation each."""
    c = stiffopt.load_robot("iiwa14").joint_compliance
    rng = np.random.default_rng(5)
    G = rng.normal(size=(7, 7))
    M = G @ G.T + 7 * np.eye(7)
    corr = M / np.sqrt(np.outer(np.diag(M), np.diag(M)))
    return corr * np.outer(rel * c, rel * c)


def _compliance_file(path, cov):
    r = stiffopt.load_robot("iiwa14")
    write_compliance_file(path, dict(zip(r.joint_names, r.joint_compliance)),
                          covariance={"parameters": list(r.joint_names), "matrix": np.asarray(cov).tolist()})
    return path


def _task(tmp_path, process, cfile, name="task.yaml"):
    robot = {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}}
    if cfile is not None:
        robot["joint_compliance"] = str(cfile)
    d = {"robot": robot, "process": process, "metric": "tolerance",
         "task": {"name": "hole", "xyz": [0.55, 0.10, 0.25], "axis": [0, 0, -1], "free_rotation": True},
         "search": {"seed": 0, "starts": 16}}
    p = tmp_path / name
    p.write_text(yaml.safe_dump(d))
    return p


def _optimise_json(task):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["optimise", str(task), "--json"]) == 0
    return json.loads(buf.getvalue())


def _robot(cov):
    r = stiffopt.load_robot("iiwa14", tool=np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.2], [0, 0, 0, 1.0]]))
    return r if cov is None else r.with_compliance_covariance(cov)


@pytest.fixture(scope="module")
def gauss_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("unc")
    cov = _cov(0.10)
    return _optimise_json(_task(tmp, GAUSS, _compliance_file(tmp / "c.yaml", cov))), cov


def test_optimise_json_values_equal_the_direct_call_on_best_and_worst(gauss_run):
    d, cov = gauss_run
    r, p = _robot(cov), Process.from_spec(GAUSS)
    for key in ("best", "worst"):
        u, q = d[key]["compliance_uncertainty"], np.array(d[key]["q"])
        assert u["samples"] == 1024
        assert u["probability_within_with_compliance_uncertainty"] == pytest.approx(
            float(with_compliance_uncertainty("probability_within", r, q, p)), abs=1e-12)
        assert u["expected_tolerance_with_compliance_uncertainty"] == pytest.approx(
            float(with_compliance_uncertainty("expected_tolerance", r, q, p)), rel=1e-12)
        assert u["probability_within"] == pytest.approx(float(get_metric("probability_within").evaluate(r, q, p)),
                                                        abs=1e-12)
        assert u["expected_tolerance"] == pytest.approx(float(get_metric("expected_tolerance").evaluate(r, q, p)),
                                                        rel=1e-12)
    b = d["best"]["compliance_uncertainty"]
    assert 0.05 < b["probability_within"] < 0.999  # a case where the probability is not saturated
    # E[m^2] is convex in c: the uncertainty adds tr(Q Sigma_c) > 0; P moves (little: the wrench's own
    # spread dominates here, see the fixed-wrench test for a case where it does not)
    assert b["expected_tolerance_with_compliance_uncertainty"] > b["expected_tolerance"]
    assert b["probability_within_with_compliance_uncertainty"] != b["probability_within"]


def test_optimise_zero_covariance_gives_the_nominal_and_no_covariance_none(tmp_path):
    d = _optimise_json(_task(tmp_path, GAUSS, _compliance_file(tmp_path / "z.yaml", np.zeros((7, 7)))))
    for key in ("best", "worst"):
        u = d[key]["compliance_uncertainty"]
        assert u["probability_within_with_compliance_uncertainty"] == pytest.approx(u["probability_within"], abs=1e-12)
        assert u["expected_tolerance_with_compliance_uncertainty"] == pytest.approx(u["expected_tolerance"], rel=1e-12)
    d = _optimise_json(_task(tmp_path, GAUSS, None, "plain.yaml"))  # the bundled compliances: no covariance
    assert d["best"]["compliance_uncertainty"] is None and d["worst"]["compliance_uncertainty"] is None


def test_optimise_table_shows_nominal_and_with_uncertainty(tmp_path, capsys):
    task = _task(tmp_path, FIXED, _compliance_file(tmp_path / "c.yaml", _cov(0.10)))
    assert main(["optimise", str(task)]) == 0
    out = capsys.readouterr().out
    assert "with the compliance uncertainty" in out and "with c unc." in out and "E[m^2]" in out
    assert "nominal P(within) of a fixed wrench is 1 (m <= 1) or 0" in out
    assert max(len(x) for x in out.splitlines()) <= 80
    assert main(["optimise", str(_task(tmp_path, FIXED, None, "plain.yaml"))]) == 0
    assert "with c unc." not in capsys.readouterr().out


def test_fixed_wrench_probability_over_the_compliances_against_monte_carlo():
    """A fixed wrench: P(within) over c ~ N(c_hat, Sigma) is exact (generalised chi-squared of
    dX = a + B c); checked by a brute-force Monte Carlo over the compliances to 1e-3."""
    cov = _cov(0.10)
    r, p = _robot(cov), Process.from_spec(FIXED)
    tol = get_metric("tolerance")
    q0 = np.array([0.3, 0.6, -0.2, -1.2, 0.4, 0.9, 0.1])
    m0 = float(tol.evaluate(r, q0, p))
    p = Process.from_spec({**FIXED, "tolerance": {"type": "cylinder", "radius": 0.8e-3 * m0 * 1.02,
                                                  "length": 5.0e-3}})  # m = 0.98: nominally within
    u = compliance_uncertainty(r, q0, p)
    assert u.probability_within == 1.0 and u.expected_tolerance == pytest.approx(float(tol.evaluate(r, q0, p)) ** 2)
    # brute force: c sampled (clipped at 0), dX = sum_j c_j C_j F from per-joint unit compliances
    Cj = np.stack([r.with_joint_compliance(np.eye(7)[j]).compliance(q0, axes="tcp") for j in range(7)])
    T = p.tolerance.matrix
    rng = np.random.default_rng(2)
    cs = np.maximum(r.joint_compliance + rng.normal(size=(400_000, 7)) @ np.linalg.cholesky(cov).T, 0)
    dX = cs @ np.einsum("jab,b->ja", Cj, p.wrench.mean)
    m2 = np.einsum("ka,ab,kb->k", dX, T, dX)
    pm, se = float(np.mean(m2 <= 1)), float(np.sqrt(np.mean(m2 <= 1) * (1 - np.mean(m2 <= 1)) / m2.size))
    assert 0.2 < u.probability_within_with_compliance_uncertainty < 0.9  # the uncertainty matters here
    assert se < 1e-3 and abs(u.probability_within_with_compliance_uncertainty - pm) < 1e-3, (u, pm, se)
    e_se = float(np.std(m2) / np.sqrt(m2.size))
    assert abs(u.expected_tolerance_with_compliance_uncertainty - np.mean(m2)) < 4 * e_se
    z = compliance_uncertainty(r.with_compliance_covariance(np.zeros((7, 7))), q0, p)
    assert z.probability_within_with_compliance_uncertainty == pytest.approx(1.0, abs=1e-12)


STUDY = """\
name: unc tiny
seed: 1
robot: {name: iiwa14, tool: {xyz: [0, 0, 0.2]}, joint_compliance: c.yaml}
process:
  tolerance: {type: cylinder, radius: 1.0e-3, length: 5.0e-3}
  wrench: {type: gaussian, mean: [0, 0, -50, 0, 0, 0], std: [10, 10, 15, 0.5, 0.5, 0.5]}
metrics: [tolerance]
compare: evaluate
search: {starts: 8, refine: 1, refine_iters: 5, self_collision: false}
targets:
  - type: list
    poses:
      - {xyz: [0.55, 0.10, 0.25], z_axis: [0, 0, -1]}
      - {xyz: [3.00, 0.00, 0.30], z_axis: [0, 0, -1]}
"""


def test_study_csv_has_the_uncertainty_columns_with_a_covariance(tmp_path):
    from stiffopt.study import load_results, load_study, run_study, write_csv

    cov = _cov(0.10)
    _compliance_file(tmp_path / "c.yaml", cov)
    (tmp_path / "s.yaml").write_text(STUDY)
    run_study(load_study(tmp_path / "s.yaml"), tmp_path / "res", workers=1, progress=False)
    res = load_results(tmp_path / "res")
    rows = list(csv.DictReader(write_csv(res).open()))
    cols = ["best_probability_within", "best_probability_within_with_compliance_uncertainty",
            "best_expected_tolerance", "best_expected_tolerance_with_compliance_uncertainty"]
    assert [r["reached"] for r in rows] == ["1", "0"]
    assert all(rows[1][c] == "" for c in cols)  # unreachable: empty
    q = res.metrics["tolerance"].q_best[0]
    u = compliance_uncertainty(_robot(cov), q, Process.from_spec(yaml.safe_load(STUDY)["process"]))
    for c in cols:
        assert float(rows[0][c]) == pytest.approx(getattr(u, c[len("best_"):]), rel=1e-12, abs=1e-15)
    from stiffopt.study.report import _uncertainty_html

    html = _uncertainty_html(res)  # the report's paragraph: the one reached target's values
    assert f"{u.probability_within_with_compliance_uncertainty:.4g} with the uncertainty" in html
    assert _uncertainty_html(type("R", (), {"compliance_uncertainty": None})()) == ""
