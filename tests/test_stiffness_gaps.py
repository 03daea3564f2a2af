"""Gaps of issue 13 items 1/3 closed by a1b: kernel warm-up and compile notice of the extended
kernels, the stiffness model named in outputs, ``--stiffness`` on compliance/evaluate, batched
element deflections, one-line errors for bad stiffness YAML."""

from __future__ import annotations

import types

import numpy as np
import pytest

import stiffopt
from stiffopt import _kernels, kinematics as kin
from stiffopt._kernels import extended as _extended_kernels


def test_warmup_includes_the_extended_kernels(monkeypatch):
    calls = []
    monkeypatch.setattr(_extended_kernels, "warmup", lambda: calls.append(1))
    names = []
    _kernels.warmup(progress=lambda i, total, name: names.append(name))
    if not _kernels.HAVE_NUMBA:
        pytest.skip("numba not available")
    assert calls == [1]
    assert "extended stiffness kernels" in names


@pytest.mark.skipif(not _kernels.HAVE_NUMBA, reason="numba not available")
def test_compile_notice_reports_the_extended_kernels(monkeypatch, capsys):
    from numba.core import event

    monkeypatch.setitem(_kernels._notice, "shown", False)
    monkeypatch.setitem(_kernels._notice, "compiled", [])
    listener = _kernels._CompileListener()
    for mod, name in ((_extended_kernels.__name__, "_tolerance_lanes"), (_extended_kernels.__name__, "_load"),
                      ("somebody.else", "_tolerance_lanes")):
        d = types.SimpleNamespace(py_func=types.SimpleNamespace(__qualname__=name, __module__=mod))
        listener.on_start(event.Event("numba:compile", event.EventStatus.START, data={"dispatcher": d}))
    assert _kernels._notice["compiled"] == ["_tolerance_lanes"]
    err = capsys.readouterr().err
    assert "compiling kernels, first run only" in err and "compiling _tolerance_lanes" in err


def _spindle_file(tmp_path):
    import yaml

    f = tmp_path / "spindle.yaml"
    f.write_text(yaml.safe_dump({"model": "extended_vjm", "tool": {"diagonal": [2e-6, 2e-6, 5e-8, 2e-5, 2e-5, 1e-6]},
                                 "links": {"iiwa_link_4": {"beam": {"section": {"type": "circle", "outer_diameter": 0.08,
                                                                                 "inner_diameter": 0.06},
                                                                     "E": 70e9, "G": 26e9}}}}))
    return f


def test_cli_compliance_and_evaluate_take_a_stiffness_model(tmp_path, capsys):
    import json

    from stiffopt.cli import main
    from stiffopt.config import stiffness_from_option

    f = _spindle_file(tmp_path)
    robot = stiffopt.load_robot("iiwa14").with_stiffness_model(stiffness_from_option(str(f)))
    q = robot.display_q
    qs = " ".join(f"{v:.17g}" for v in q)
    assert main(["compliance", "--q", qs, "--stiffness", str(f), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(np.array(out["compliance"]), robot.compliance(q), rtol=1e-12)
    assert out["stiffness_model"]["model"] == "extended_vjm" and out["stiffness_model"]["parameters_given"]
    assert len(out["stiffness_model"]["parameters_hash"]) == 12
    assert main(["compliance", "--q", qs, "--json"]) == 0  # default VJM differs
    out = json.loads(capsys.readouterr().out)
    assert out["stiffness_model"] == {"model": "vjm", "parameters_given": False, "parameters_hash": None}
    assert not np.allclose(np.array(out["compliance"]), robot.compliance(q), rtol=1e-3)
    assert main(["compliance", "--q", qs, "--stiffness", str(f)]) == 0
    assert "stiffness model extended_vjm (parameters given, hash" in capsys.readouterr().out

    wr = "0 0 -50 0 0 0"
    assert main(["evaluate", "--q", qs, "--tolerance", "cylinder radius=0.5e-3 length=5e-3", "--wrench", wr,
                 "--stiffness", str(f), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    from stiffopt.process import FixedWrench, Process

    proc = Process(tolerance=stiffopt.process.cylinder(radius=0.5e-3, length=5e-3),
                   wrench=FixedWrench(force=[0, 0, -50], moment=[0, 0, 0]))
    m = float(stiffopt.metrics.get_metric("tolerance").evaluate(robot, q, proc))
    assert out["configurations"][0]["metrics"]["tolerance"] == pytest.approx(m, rel=1e-9)
    assert out["stiffness_model"]["model"] == "extended_vjm"
    assert main(["evaluate", "--q", qs, "--tolerance", "cylinder radius=0.5e-3 length=5e-3", "--wrench", wr,
                 "--stiffness", str(f)]) == 0
    assert "stiffness model extended_vjm" in capsys.readouterr().out
    for cmd in (["compliance"], ["evaluate", "--q", qs]):
        assert main(cmd + ["--stiffness", "vjn"]) == 2
        err = capsys.readouterr().err.strip()
        assert "did you mean 'vjm'" in err and len(err.splitlines()) == 1


def test_extended_element_deflections_take_a_batch_and_equal_the_compiled_deflection():
    from conftest import random_q
    from stiffopt.geometry import pose_from_xyz_rpy
    from stiffopt.stiffness import ExtendedVJM

    robot = stiffopt.load_robot("iiwa14", tool=pose_from_xyz_rpy([0.02, -0.01, 0.2], [0.0, 0.3, 0.1]))
    robot = robot.with_stiffness_model(ExtendedVJM(**ExtendedVJM.example_params()))
    Q = random_q(robot, 12, seed=5).reshape(3, 4, robot.n)
    rng = np.random.default_rng(7)
    F = rng.normal(size=(3, 4, 6)) * np.array([50, 50, 50, 5, 5, 5])
    e = robot.element_deflections(Q, F)
    assert e.dq.shape == (3, 4, robot.n) and e.links.shape == (3, 4, robot.n, 6)
    assert e.tool.shape == e.base.shape == e.tcp.shape == (3, 4, 6)
    C = robot.compliance(Q, axes="base", check=False)  # the compiled kernel when numba is there
    d = np.einsum("...ij,...j->...i", C, F)
    np.testing.assert_allclose(e.tcp, d, rtol=0, atol=1e-12 * np.abs(d).max())
    np.testing.assert_allclose(e.tcp, robot.deflection(Q, F), rtol=0, atol=1e-12 * np.abs(d).max())
    # every slice equals the single-configuration call; one wrench broadcasts over the batch
    one = robot.element_deflections(Q[1, 2], F[1, 2])
    for name in ("dq", "links", "tool", "base", "tcp"):
        np.testing.assert_allclose(getattr(e, name)[1, 2], getattr(one, name), rtol=1e-13, atol=1e-18)
    b = robot.element_deflections(Q, F[0, 0])
    np.testing.assert_allclose(b.tcp, np.einsum("...ij,j->...i", C, F[0, 0]), rtol=0,
                               atol=1e-12 * np.abs(d).max())
    assert np.abs(e.links).max() > 0 and np.abs(e.tool).max() > 0


def _beam(**kw):
    b = {"section": {"type": "circle", "outer_diameter": 0.08, "inner_diameter": 0.06}, "E": 70e9, "G": 26e9}
    return {"beam": {**b, **kw}}


def _m(**kw):
    return {"model": "extended_vjm", **kw}


_EYE = np.eye(6) * 1e-7
_NONSYM = _EYE.copy()
_NONSYM[0, 1] = 1e-8
_INDEF = _EYE.copy()
_INDEF[2, 2] = -1e-7


@pytest.mark.parametrize("data, pattern", [
    (_m(links={"iiwa_link_4": _beam(E=-1.0)}), r"links\.iiwa_link_4\.beam\.E: .*greater than 0 \(got -1\.0\)"),
    (_m(links={"iiwa_link_4": _beam(E=0.0)}), r"beam\.E: .*greater than 0 \(got 0\.0\)"),
    (_m(links={"iiwa_link_4": _beam(E=float("nan"))}), r"beam\.E: .*finite number \(got nan\)"),
    (_m(links={"iiwa_link_4": _beam(G=float("inf"))}), r"beam\.G: .*finite number \(got inf\)"),
    (_m(links={"iiwa_link_4": _beam(G=0)}), r"beam\.G: .*greater than 0 \(got 0\)"),
    (_m(links={"iiwa_link_4": _beam(section={"type": "circle", "outer_diameter": 0.08, "inner_diameter": 0.09})}),
     r"section\.circle: inner_diameter 0\.09 m must be smaller than outer_diameter 0\.08 m"),
    (_m(links={"iiwa_link_4": _beam(section={"type": "rectangle", "width": 0.08, "height": 0.06, "wall": 0.04})}),
     r"section\.rectangle: wall 0\.04 m must be less than half of width and height"),
    (_m(links={"forearm": {"diagonal": [1e-7] * 6}}), r"unknown link .* 'forearm' \(valid: iiwa_link_1, "),
    (_m(tool={"matrix": _NONSYM.tolist()}), r"tool: matrix must be symmetric: entry \[0,1\] = 1e-08 differs"),
    (_m(tool={"matrix": _INDEF.tolist()}), r"tool: matrix must be positive semi-definite .*eigenvalue -1e-07"),
    (_m(tool={"diagonal": [1e-7, float("nan")] + [1e-7] * 4}), r"tool\.diagonal\[1\]: .*finite number \(got nan\)"),
    (_m(tool={"diagonal": [1e-7] * 6, "rpy": [0, float("nan"), 0]}), r"tool\.rpy\[1\]: .*finite"),
    # the point and axes are xyz + rpy: a rotation matrix (possibly not rigid) is not accepted at all
    (_m(tool={"diagonal": [1e-7] * 6, "rotation": [[2, 0, 0], [0, 1, 0], [0, 0, 1]]}),
     r"tool\.rotation: unknown key \(valid: matrix, diagonal, xyz, rpy\)"),
    (_m(base={"diagonal": [1e-7] * 6, "frame": np.diag([2.0, 1, 1, 1]).tolist()}), r"base\.frame: unknown key"),
    ({"model": "beamy"}, r"unknown stiffness model 'beamy' \(valid: extended_vjm, vjm"),
    ({"model": "vjm", "links": {"iiwa_link_4": {"diagonal": [1e-7] * 6}}},
     r"stiffness model 'vjm': unknown parameter\(s\) links = \{'iiwa_link_4'.*valid parameters: none "
     r"\(model 'extended_vjm' takes links\)"),
])
def test_bad_stiffness_yaml_is_one_line_naming_field_value_and_valid(tmp_path, capsys, data, pattern):
    import re

    import yaml

    from stiffopt.cli import main

    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(data))
    assert main(["compliance", "--stiffness", str(f)]) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("no --q")]
    assert len(err) == 1 and err[0].startswith("error: ") and "Traceback" not in err[0]
    assert re.search(pattern, err[0]), err[0]


_EXT = {"model": "extended_vjm", "tool": {"diagonal": [2e-6, 2e-6, 5e-8, 2e-5, 2e-5, 1e-6]}}


def test_optimise_and_path_outputs_name_the_stiffness_model(tmp_path, capsys):
    import json
    from pathlib import Path

    import yaml

    from stiffopt.cli import main
    from stiffopt.stiffness import ExtendedVJM

    ex = Path(__file__).resolve().parents[1] / "examples"
    want = ExtendedVJM(tool=_EXT["tool"]).describe()
    d = yaml.safe_load((ex / "drill_hole.yaml").read_text())
    d["robot"]["stiffness"] = _EXT
    p = tmp_path / "drill_ext.yaml"
    p.write_text(yaml.safe_dump(d))
    assert main(["optimise", str(p), "--json", "--starts", "8"]) == 0
    assert json.loads(capsys.readouterr().out)["stiffness_model"] == want
    assert main(["optimise", str(p), "--starts", "8"]) == 0
    assert f"stiffness model extended_vjm (parameters given, hash {want['parameters_hash']})" in capsys.readouterr().out
    d = yaml.safe_load((ex / "milling_contour.yaml").read_text())
    d["path"]["waypoints"] = d["path"]["waypoints"][:4]
    d["path"].update(samples=6, refine_iters=2)
    d["search"]["starts"] = 8
    p = tmp_path / "path.yaml"
    p.write_text(yaml.safe_dump(d))
    assert main(["path", str(p), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stiffness_model"]["model"] == "vjm"
    d["robot"]["stiffness"] = _EXT
    p.write_text(yaml.safe_dump(d))
    assert main(["path", str(p)]) == 0
    assert "stiffness model extended_vjm (parameters given" in capsys.readouterr().out


def test_study_results_csv_and_summary_name_the_stiffness_model(tmp_path, capsys):
    import csv

    import yaml

    from stiffopt.cli import main
    from test_cli_study import TINY

    d = yaml.safe_load(TINY)
    d.setdefault("robot", {})["stiffness"] = _EXT
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(d))
    out = tmp_path / "res"
    assert main(["study", str(cfg), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    h = stiffopt.stiffness.ExtendedVJM(tool=_EXT["tool"]).describe()["parameters_hash"]
    assert f"stiffness model extended_vjm (parameters given, hash {h})" in capsys.readouterr().out
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert {r["stiffness_model"] for r in rows} == {f"extended_vjm {h}"}
    import json

    assert json.loads((out / "report" / "summary.json").read_text())["stiffness_model"]["parameters_hash"] == h
    assert f"Stiffness model: extended_vjm (parameters given, hash {h})" in (out / "report" / "index.html").read_text()


def test_the_examples_of_docs_stiffness_run_as_written(tmp_path, capsys):
    import re
    from pathlib import Path

    import yaml

    from stiffopt.cli import main
    from stiffopt.config import RobotSpec

    text = (Path(__file__).resolve().parents[1] / "docs" / "stiffness.md").read_text()
    blocks = re.findall(r"```(yaml|python)\n(.*?)```", text, flags=re.S)
    assert {k for k, _ in blocks} == {"yaml", "python"}
    for kind, body in blocks:
        if kind == "yaml":
            data = yaml.safe_load(body)
            robot = RobotSpec.model_validate(data["robot"]).build()
            assert robot.stiffness_model.name == data["robot"]["stiffness"]["model"]
            f = tmp_path / "spindle.yaml"
            f.write_text(yaml.safe_dump(data["robot"]["stiffness"]))
            assert main(["compliance", "--stiffness", str(f)]) == 0
            assert main(["evaluate", "--stiffness", str(f), "--q", "0 0.5 0 -1 0 1 0",
                         "--tolerance", "cylinder radius=0.5e-3 length=5e-3", "--wrench", "0 0 -50 0 0 0"]) == 0
            assert main(["view", "--stiffness", str(f), "--port", "0", "--no-browser", "--exit-after-start"]) == 0
        else:
            ns: dict = {}
            exec(compile(body, "docs/stiffness.md", "exec"), ns)
            assert ns["C"].shape == (6, 6) and ns["d"].tcp.shape == (6,)
    capsys.readouterr()
