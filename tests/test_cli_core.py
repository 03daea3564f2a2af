"""CLI: core commands in-process, exit codes and error text."""

import json

import numpy as np
import pytest

from stiffopt.cli import main


def run(capsys, *args):
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_robots(capsys):
    code, out, _ = run(capsys, "robots", "--json")
    assert code == 0
    data = json.loads(out)
    assert data[0]["name"] == "iiwa14" and len(data[0]["joints"]) == 7


def test_compliance_json_matches_api(capsys, iiwa):
    q = "0 0.5 0 -1 0 1 0"
    code, out, _ = run(capsys, "compliance", "--robot", "iiwa14", "--q", q, "--wrench", "0 0 -50 0 0 0", "--json")
    assert code == 0
    data = json.loads(out)
    qv = np.array([0, 0.5, 0, -1, 0, 1, 0])
    np.testing.assert_allclose(data["compliance"], iiwa.compliance(qv), atol=1e-18)
    # the wrench is in TCP axes (one convention with evaluate and the process configs); the
    # deflection is printed in --axes (base): rotate the wrench into base axes for the API
    R = iiwa.fk(qv)[:3, :3]
    F_base = np.concatenate([R @ [0, 0, -50], np.zeros(3)])
    np.testing.assert_allclose(data["deflection"], iiwa.deflection(qv, F_base), atol=1e-15)
    np.testing.assert_allclose(data["deflection_tcp"], iiwa.deflection(qv, [0, 0, -50, 0, 0, 0], axes="tcp"),
                               atol=1e-15)
    assert data["wrench_axes"] == "tcp" and data["q_default"] is False
    w = np.linalg.eigvalsh(iiwa.compliance(qv))
    np.testing.assert_allclose(data["eigenvalues"], w, rtol=1e-9)


def test_compliance_table(capsys):
    code, out, _ = run(capsys, "compliance", "--q", "0,30,0,-60,0,60,0", "--deg", "--wrench", "0,0,-50,0,0,0")
    assert code == 0 and "eigen-decomposition" in out and "deflection" in out


def test_small_angle_json(capsys):
    code, out, _ = run(capsys, "small-angle", "iiwa14", "--json")
    assert code == 0
    rows = json.loads(out)
    assert rows[0]["max_deflection"] == pytest.approx(80e-6 * 320)


@pytest.mark.parametrize("args,fragment", [
    (("compliance", "--q", "0 0 0"), "--q needs 7 values"),
    (("compliance", "--q", "0 0 0 0 0 0 x"), "must be numbers"),
    (("compliance", "--q", "0 3 0 0 0 0 0"), "outside the joint limits"),
    (("compliance", "--robot", "iwa14"), "did you mean 'iiwa14'"),
    (("compliance", "--robot", "/nonexistent/robot.urdf"), "does not exist"),
    (("compliance", "--axes", "world"), "--axes must be"),
    (("compliance", "--wrench", "1 2"), "--wrench needs 6 values"),
])
def test_cli_errors_exit_2_one_line(capsys, args, fragment):
    code, out, err = run(capsys, *args)
    assert code == 2
    assert fragment in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_usage_error_exit_2(capsys):
    code, _, err = run(capsys, "compliance", "--no-such-option")
    assert code == 2 and "Traceback" not in err


def test_typer_exit_code_is_kept(capsys):
    import typer

    from stiffopt.cli import app

    @app.command("_exit-test", hidden=True)
    def _exit_test(code: int = 3) -> None:
        raise typer.Exit(code)

    try:
        assert main(["_exit-test", "--code", "3"]) == 3
        assert main(["_exit-test", "--code", "0"]) == 0
    finally:
        app.registered_commands[:] = [c for c in app.registered_commands if c.name != "_exit-test"]


def test_limit_error_in_degrees_with_deg(capsys):
    code, _, err = run(capsys, "compliance", "--q", "0 300 0 0 0 0 0", "--deg")
    assert code == 2 and "= 300 deg is outside the joint limits [-120, 120] deg" in err
