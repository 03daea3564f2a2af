"""Issue 9: a catalogue of bad inputs across the CLI and the Python API.

Every CLI case must exit with code 2, print exactly one line on stderr containing the expected
fragment, and no traceback. Every API case must raise from the ``StiffoptError`` family (with the
built-in base class where that fits) with a one-line message containing the fragment.
"""

from __future__ import annotations

import sqlite3
import textwrap
from pathlib import Path

import numpy as np
import pytest

import stiffopt
from stiffopt.cli import main

from stiffopt.robots import IIWA14_URDF as IIWA  # noqa: E402
Q0 = "0 0.5 0 -1 0 1 0"

GOOD_TASK = textwrap.dedent("""\
    robot: {name: iiwa14, tool: {xyz: [0, 0, 0.2]}}
    process:
      tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
      wrench: {type: fixed, force: [0, 0, -50], moment: [0, 0, 0]}
    metric: tolerance
    task: {xyz: [0.55, 0.10, 0.25], axis: [0, 0, -1], free_rotation: true}
    search: {seed: 0, starts: 12}
    """)

GOOD_STUDY = textwrap.dedent("""\
    name: catalogue
    seed: 1
    robot: {name: iiwa14, tool: {xyz: [0, 0, 0.2]}}
    process:
      tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
      wrench: {type: gaussian, mean: [0, 0, -50, 0, 0, 0], std: [0, 0, 5, 0, 0, 0]}
    metrics: [tolerance]
    search: {starts: 8, refine: 1, refine_iters: 5, self_collision: false}
    targets:
      - type: list
        poses:
          - {xyz: [0.55, 0.10, 0.25], z_axis: [0, 0, -1]}
    """)

LOG_HEADER = "time," + ",".join(f"q_cmd_{j},q_msr_{j},tau_ext_{j}" for j in range(1, 8))


def _log(rows: list[list[float]]) -> str:
    return LOG_HEADER + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n"


def _write(d: Path, name: str, content: str | bytes) -> Path:
    p = d / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content)
    return p


# --------------------------------------------------------------------------------------- CLI
# each case: (id, function(tmp_path) -> argv, expected fragment of the one error line)
def _cli_cases():
    urdf_text = IIWA.read_text()
    return [
        ("q-wrong-length", lambda d: ["compliance", "--q", "0 0 0"], "--q needs 7 values"),
        ("q-not-numbers", lambda d: ["compliance", "--q", "0 0 0 0 0 0 x"], "must be numbers"),
        ("q-nan", lambda d: ["compliance", "--q", "0 0 0 nan 0 0 0"], "NaN"),
        ("q-inf", lambda d: ["compliance", "--q", "0 0 0 inf 0 0 0"], "inf"),
        ("q-out-of-limits", lambda d: ["compliance", "--q", "0 2.5 0 0 0 0 0"], "outside the joint limits"),
        ("unknown-robot", lambda d: ["compliance", "--robot", "iwa14"], "did you mean 'iiwa14'"),
        ("urdf-missing", lambda d: ["compliance", "--robot", str(d / "none.urdf")], "does not exist"),
        ("urdf-empty", lambda d: ["compliance", "--robot", str(_write(d, "e.urdf", ""))], "is empty"),
        ("urdf-binary", lambda d: ["compliance", "--robot", str(_write(d, "b.urdf", bytes(range(256)) * 4))], "binary"),
        ("urdf-truncated", lambda d: ["compliance", "--robot", str(_write(d, "t.urdf", urdf_text[:700]))], "not well-formed"),
        ("wrench-length", lambda d: ["compliance", "--wrench", "1 2 3"], "--wrench needs 6 values"),
        ("axes-unknown", lambda d: ["compliance", "--axes", "world"], "--axes must be"),
        ("metric-unknown", lambda d: ["evaluate", "--q", Q0, "--process", "drilling", "-m", "tolerence"], "did you mean 'tolerance'"),
        ("metric-incompatible", lambda d: ["evaluate", "--q", Q0, "--tolerance", "cylinder radius=0.5e-3 length=5e-3",
                                           "--wrench", "{type: fixed, force: [0, 0, -50]}", "-m", "probability_within"], "needs a gaussian wrench"),
        ("tolerance-negative-radius", lambda d: ["evaluate", "--q", Q0, "--tolerance", "cylinder radius=-1 length=0.005",
                                                 "--wrench", "{type: fixed, force: [0, 0, -50]}", "-m", "tolerance"], "radius must be > 0"),
        ("process-file-missing", lambda d: ["evaluate", "--q", Q0, "--process", str(d / "none.yaml"), "-m", "tolerance"], "none.yaml"),
        ("process-file-malformed", lambda d: ["evaluate", "--q", Q0, "--process", str(_write(d, "p.yaml", "tolerance: {type: cylinder\n")),
                                              "-m", "tolerance"], "YAML"),
        ("task-missing", lambda d: ["optimise", str(d / "none.yaml")], "does not exist"),
        ("task-malformed-yaml", lambda d: ["optimise", str(_write(d, "m.yaml", "robot: {name: iiwa14\n"))], "malformed YAML"),
        ("task-unknown-key", lambda d: ["optimise", str(_write(d, "u.yaml", GOOD_TASK.replace("metric:", "metrc:")))], "did you mean 'metric'"),
        ("task-wrong-type", lambda d: ["optimise", str(_write(d, "w.yaml", GOOD_TASK.replace("starts: 12", "starts: many")))], "search.starts"),
        ("task-unknown-metric", lambda d: ["optimise", str(_write(d, "um.yaml", GOOD_TASK.replace("metric: tolerance", "metric: stiffnes")))], "unknown metric 'stiffnes'"),
        ("task-binary", lambda d: ["optimise", str(_write(d, "bin.yaml", b"\x00\x01\x02\xff" * 50))], "bin.yaml"),
        ("task-empty", lambda d: ["optimise", str(_write(d, "empty.yaml", ""))], "empty.yaml"),
        ("log-missing", lambda d: ["identify", str(d / "none.csv"), "--out", str(d / "c.yaml")], "none.csv"),
        ("log-empty", lambda d: ["identify", str(_write(d, "e.csv", "")), "--out", str(d / "c.yaml")], "empty"),
        ("log-missing-columns", lambda d: ["identify", str(_write(d, "mc.csv", "time,q_cmd_1\n0,0\n")), "--out", str(d / "c.yaml")], "missing column"),
        ("log-time-not-monotonic", lambda d: ["identify", str(_write(d, "nm.csv", _log([[t] + [0.0] * 21 for t in (0, 1, 2, 3, 4, 3.5, 6, 7, 8, 9, 10, 11)]))),
                                              "--out", str(d / "c.yaml")], "time"),
        ("log-not-numbers", lambda d: ["identify", str(_write(d, "nn.csv", _log([[0.0] + [0.0] * 21]) + "1.0" + ",abc" * 21 + "\n")),
                                       "--out", str(d / "c.yaml")], "abc"),
        ("samples-too-few", lambda d: ["validate", str(_write(d, "s.csv", "m,perf\n1,2\n2,3\n")), "--performance", "perf"], "3"),
        ("samples-missing-performance", lambda d: ["validate", str(_write(d, "s2.csv", "m,perf\n1,2\n2,3\n3,1\n4,5\n")), "--performance", "diameter"], "diameter"),
        ("study-config-missing", lambda d: ["study", str(d / "none.yaml"), "--out", str(d / "out")], "none.yaml"),
        ("study-unknown-key", lambda d: ["study", str(_write(d, "su.yaml", GOOD_STUDY.replace("metrics:", "metrix:"))), "--out", str(d / "o1")], "did you mean 'metrics'"),
        ("study-empty-targets", lambda d: ["study", str(_write(d, "se.yaml", GOOD_STUDY.split("targets:")[0] + "targets: []\n")), "--out", str(d / "o2")], "target"),
        ("study-corrupt-store", lambda d: _corrupt_store(d), "results.sqlite"),
        ("study-foreign-sqlite", lambda d: _foreign_store(d), "results.sqlite"),
        ("view-results-without-results", lambda d: ["view", str(_mkdir(d / "emptyresults")), "--no-browser"], "emptyresults"),
        ("plot-negative-eps", lambda d: ["plot", "tolerance", "--eps", "-1", "--out", str(d / "f.png")], "eps"),
        ("small-angle-unknown-robot", lambda d: ["small-angle", "iiwa7"], "unknown robot 'iiwa7'"),
    ]


def _mkdir(p: Path) -> Path:
    p.mkdir(parents=True, exist_ok=True)
    return p


def _corrupt_store(d: Path) -> list[str]:
    cfg = _write(d, "cs.yaml", GOOD_STUDY)
    out = _mkdir(d / "corrupt")
    (out / "results.sqlite").write_bytes(b"this is not a database" * 100)
    return ["study", str(cfg), "--out", str(out), "--workers", "1", "--no-progress"]


def _foreign_store(d: Path) -> list[str]:
    cfg = _write(d, "fs.yaml", GOOD_STUDY)
    out = _mkdir(d / "foreign")
    con = sqlite3.connect(out / "results.sqlite")
    con.execute("CREATE TABLE customers (id INTEGER, name TEXT)")
    con.commit()
    con.close()
    return ["study", str(cfg), "--out", str(out), "--workers", "1", "--no-progress"]


CLI_CASES = _cli_cases()


@pytest.mark.parametrize("argv_fn,fragment", [c[1:] for c in CLI_CASES], ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input(tmp_path, capsys, argv_fn, fragment):
    argv = argv_fn(tmp_path)
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2, (argv, out, err)
    assert "Traceback" not in err and "Traceback" not in out
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    assert fragment.lower() in lines[0].lower(), (fragment, lines[0])


# --------------------------------------------------------------------------------------- API
def _api_cases():
    from stiffopt import batch, gchisq, metrics, screw
    from stiffopt.process import tolerance as tolerances
    from stiffopt.process import GaussianWrench

    robot = stiffopt.load_robot("iiwa14")
    T = tolerances.cylinder(radius=0.5e-3, length=5e-3).matrix
    return [
        ("unknown-tip", lambda: stiffopt.Robot.from_urdf(IIWA, tip="iiwa_link_8", joint_compliance=[1e-4] * 7),
         stiffopt.UnknownNameError, "did you mean"),
        ("compliance-negative", lambda: stiffopt.load_robot("iiwa14", joint_compliance=[1e-4] * 6 + [-1]),
         stiffopt.InputError, ">= 0"),
        ("compliance-count", lambda: stiffopt.load_robot("iiwa14", joint_compliance=[1e-4] * 3),
         stiffopt.ShapeError, "expected 7"),
        ("unknown-joint-name", lambda: robot.joint_index("iiwa_joint_9"), stiffopt.UnknownNameError, "iiwa_joint_"),
        ("q-shape", lambda: robot.fk(np.zeros((2, 6))), stiffopt.ShapeError, "(..., 7)"),
        ("tolerance-nonsymmetric", lambda: tolerances.from_matrix(np.triu(np.ones((6, 6)))), stiffopt.InputError, "symmetric"),
        ("tolerance-indefinite", lambda: tolerances.from_matrix(np.diag([1, 1, 1, 1, 1, -1.0])), stiffopt.InputError, "semi-definite"),
        ("tolerance-nan", lambda: tolerances.from_matrix(np.full((6, 6), np.nan)), stiffopt.InputError, "nan"),
        ("cylinder-negative", lambda: tolerances.cylinder(radius=-1e-3, length=5e-3), stiffopt.InputError, "radius"),
        ("metric-shapes", lambda: metrics.tolerance(np.zeros((3, 6, 6)), T, np.zeros(5)), stiffopt.ShapeError, "(..., 6)"),
        ("cov-not-psd", lambda: GaussianWrench(mean=np.zeros(6), cov=-np.eye(6)), stiffopt.InputError, "semi-definite"),
        ("gchisq-negative-dof", lambda: gchisq.cdf(1.0, [1.0], [-1.0], [0.0]), stiffopt.InputError, "dof"),
        ("selection-index", lambda: screw.selection_matrix([0, 6]), stiffopt.InputError, "0..5"),
        ("singular-stiffness", lambda: robot.stiffness(np.zeros(7)), stiffopt.SingularityError, "singular"),
        ("batch-nan-wrench", lambda: batch.tolerance_metric(robot, np.zeros(7), T, [np.nan] * 6), stiffopt.InputError, "NaN"),
        ("unknown-metric", lambda: metrics.get_metric("isometri"), stiffopt.UnknownNameError, "did you mean 'isometry'"),
        ("incompatible-metric", lambda: metrics.get_metric("relative_tolerance").check_compatible(
            robot.with_stiffness_model(_NonLinear()), {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                                                       "wrench": {"type": "direction", "direction": [0, 0, 1, 0, 0, 0]}}),
         stiffopt.IncompatibleError, "linear"),
    ]


class _NonLinear:
    name = "nonlinear_test"
    linear = False

    def compliance(self, robot, q, axes="base"):  # pragma: no cover - never reached
        raise AssertionError


API_CASES = _api_cases()


@pytest.mark.parametrize("fn,exc,fragment", [c[1:] for c in API_CASES], ids=[c[0] for c in API_CASES])
def test_api_bad_input(fn, exc, fragment):
    with pytest.raises(exc) as e:
        fn()
    assert isinstance(e.value, stiffopt.StiffoptError)
    msg = str(e.value)
    assert "\n" not in msg and fragment.lower() in msg.lower(), msg


def test_catalogue_size():
    assert len(CLI_CASES) + len(API_CASES) >= 40


EXTRA_CLI = [
    ("identify-out-folder-missing", lambda d: ["identify", str(_synthetic_log(d)), "--out", str(d / "no" / "c.yaml")], "does not exist"),
    ("study-nan-in-pose", lambda d: ["study", str(_write(d, "nan.yaml", GOOD_STUDY.replace("[0.55, 0.10, 0.25]", "[.nan, 0.10, 0.25]"))),
                                     "--out", str(d / "o3")], "finite number"),
    ("study-bad-scheduler", lambda d: ["study", str(_write(d, "sch.yaml", GOOD_STUDY)), "--out", str(d / "o4"),
                                       "--scheduler", "banana", "--no-progress"], "--scheduler 'banana'"),
]


def _synthetic_log(d: Path) -> Path:
    from stiffopt.identify.synthetic_log import synthetic_log

    p = d / "log.csv"
    synthetic_log(seed=0).write_csv(p)
    return p


@pytest.mark.parametrize("argv_fn,fragment", [c[1:] for c in EXTRA_CLI], ids=[c[0] for c in EXTRA_CLI])
def test_cli_bad_input_found_in_review(tmp_path, capsys, argv_fn, fragment):
    test_cli_bad_input(tmp_path, capsys, argv_fn, fragment)


# ------------------------------------------------------------------------------------- issue 15
def _nested(depth: int) -> str:
    return "[" * depth + "]" * depth


def _fifo(d: Path) -> Path:
    import os

    p = d / "fifo.yaml"
    os.mkfifo(p)
    return p


def _degenerate_mesh_study(d: Path) -> Path:
    (d / "flat.stl").write_text("solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n"
                                "vertex 2 0 0\nendloop\nendfacet\nendsolid x\n")
    return _write(d, "deg.yaml", GOOD_STUDY.split("targets:")[0]
                  + "targets:\n  - {type: mesh, file: flat.stl, count: 3}\n")


def _exported(d: Path, name: str) -> Path:
    """A finished study in ``d/name`` (one target)."""
    out = d / name
    assert main(["study", str(_write(d, f"{name}.yaml", GOOD_STUDY)), "--out", str(out), "--workers", "1",
                 "--no-progress"]) == 0
    return out


def _csv_dir_study(d: Path) -> list[str]:
    import shutil

    out = _exported(d, "csvdir")
    (out / "results.csv").unlink()
    (out / "results.csv").mkdir()
    shutil.rmtree(out / "report")
    return ["study-export", str(out)]


def _report_file_study(d: Path) -> list[str]:
    import shutil

    out = _exported(d, "repfile")
    shutil.rmtree(out / "report")
    (out / "report").write_text("a file")
    return ["study-export", str(out)]


def _bad_log(d: Path, name: str, tail: str) -> Path:
    return _write(d, name, _log([[float(t)] + [0.0] * 21 for t in range(12)]) + tail)


GRID = GOOD_STUDY.split("targets:")[0] + "targets:\n  - {type: grid, x: %s, y: 0.0, z: 0.2}\n"
DRILL_PROC = ["--tolerance", "cylinder radius=0.5e-3 length=5e-3", "--wrench", "{type: fixed, force: [0, 0, -50]}"]

ISSUE15_CLI = [
    # tracebacks instead of one line
    ("yaml-deeply-nested", lambda d: ["study", str(_write(d, "deep.yaml", GOOD_STUDY + f"table: {_nested(500)}\n")),
                                      "--out", str(d / "o")], "nested more than 64 levels"),
    ("inline-wrench-deeply-nested", lambda d: ["evaluate", "--q", Q0, "--tolerance", "cylinder radius=0.5e-3 length=5e-3",
                                               "--wrench", "{type: fixed, force: " + _nested(5000) + "}", "-m", "tolerance"],
     "nested more than 64 levels"),
    ("yaml-huge-int", lambda d: ["study", str(_write(d, "int.yaml", GOOD_STUDY.replace("seed: 1", "seed: " + "9" * 5000))),
                                 "--out", str(d / "o")], "5000 digits"),
    ("study-seed-negative", lambda d: ["study", str(_write(d, "sn.yaml", GOOD_STUDY.replace("seed: 1", "seed: -1"))),
                                       "--out", str(d / "o")], "seed"),
    ("study-seed-above-2-32", lambda d: ["study", str(_write(d, "sb.yaml", GOOD_STUDY.replace("seed: 1", f"seed: {2**32}"))),
                                         "--out", str(d / "o")], "seed"),
    ("cli-seed-above-2-32", lambda d: ["study", str(_write(d, "sc.yaml", GOOD_STUDY)), "--out", str(d / "o"),
                                       "--seed", str(2**32 + 1)], "--seed"),
    ("task-search-seed-negative", lambda d: ["optimise", str(_write(d, "ts.yaml", GOOD_TASK.replace("seed: 0", "seed: -1")))],
     "search.seed"),
    ("tolerance-radius-tiny", lambda d: ["evaluate", "--q", Q0, "--tolerance", "cylinder radius=1e-200 length=5e-3",
                                         "--wrench", "{type: fixed, force: [0, 0, -50]}", "-m", "tolerance"], "outside the range"),
    ("tolerance-radius-huge", lambda d: ["evaluate", "--q", Q0, "--tolerance", "cylinder radius=1e308 length=5e-3",
                                         "--wrench", "{type: fixed, force: [0, 0, -50]}", "-m", "tolerance"], "outside the range"),
    ("fd-step-huge", lambda d: ["optimise", str(_write(d, "fd.yaml", GOOD_TASK.replace("starts: 12", "starts: 12, fd_step: 1.0e+300")))],
     "search.fd_step"),
    ("plot-eps-huge", lambda d: ["plot", "tolerance", "--eps", "1e308", "--out", str(d / "f.png")], "--eps"),
    ("grid-step-denormal", lambda d: ["study", str(_write(d, "g.yaml", GRID % "{start: 0.3, stop: 0.9, step: 5.0e-324}")),
                                      "--out", str(d / "o")], "limit of 100000"),
    ("robot-name-1mb", lambda d: ["compliance", "--robot", "x" * 1_000_000], "unknown robot"),
    ("robot-urdf-name-too-long", lambda d: ["compliance", "--robot", str(d / ("x" * 300 + ".urdf"))], "File name too long"),
    ("out-name-too-long", lambda d: ["study", str(_write(d, "ol.yaml", GOOD_STUDY)), "--out", str(d / ("o" * 300)),
                                     "--workers", "1", "--no-progress"], "File name too long"),
    ("csv-field-over-1mib", lambda d: ["identify", str(_bad_log(d, "f.csv", "1.0" + ",0" * 20 + "," + "9" * (1 << 21) + "\n"))],
     "longer than"),
    ("csv-field-over-128kib", lambda d: ["identify", str(_bad_log(d, "g.csv", "12.0" + ",0" * 20 + "," + "x" * 200_000 + "\n"))],
     "is not a number"),
    ("csv-unterminated-quote", lambda d: ["identify", str(_bad_log(d, "q.csv", '12.0,"0' + ",0" * 20 + "\n13.0" + ",0" * 21 + "\n"))],
     "unterminated quoted field"),
    ("identify-out-is-a-folder", lambda d: ["identify", str(_synthetic_log(d)), "--out", str(_mkdir(d / "odir"))], "is a folder"),
    ("identify-plots-is-a-file", lambda d: ["identify", str(_synthetic_log(d)), "--plots", str(_write(d, "pf", "x"))], "is a file"),
    ("results-csv-is-a-folder", _csv_dir_study, "is a folder"),
    ("report-path-is-a-file", _report_file_study, "is a file"),
    # smaller
    ("usage-error-one-line", lambda d: ["compliance", "--bogus"], "No such option"),
    ("force-1e308", lambda d: ["evaluate", "--q", Q0, "--tolerance", "cylinder radius=0.5e-3 length=5e-3",
                               "--wrench", "{type: fixed, force: [0, 0, -1.0e+308]}", "-m", "tolerance"], "not a process load"),
    ("task-force-1e308", lambda d: ["optimise", str(_write(d, "f308.yaml", GOOD_TASK.replace("[0, 0, -50]", "[0, 0, -1.0e+308]")))],
     "not a process load"),
    ("out-empty", lambda d: ["study", str(_write(d, "oe.yaml", GOOD_STUDY)), "--out", ""], "--out is an empty path"),
    ("out-empty-equals", lambda d: ["study", str(_write(d, "oe2.yaml", GOOD_STUDY)), "--out="], "--out is an empty path"),
    ("input-fifo", lambda d: ["study", str(_fifo(d)), "--out", str(d / "o")], "is a FIFO"),
    ("input-folder", lambda d: ["study", str(_mkdir(d / "cfgdir")), "--out", str(d / "o")], "is a folder"),
    ("input-dev-zero", lambda d: ["study", "/dev/zero", "--out", str(d / "o")], "is a device"),
    ("urdf-folder", lambda d: ["compliance", "--robot", str(_mkdir(d / "r.urdf"))], "is a folder"),
    ("log-dev-zero", lambda d: ["identify", "/dev/zero"], "is a device"),
    ("degenerate-mesh-names-file", lambda d: ["study", str(_degenerate_mesh_study(d)), "--out", str(d / "o")], "flat.stl"),
    ("duplicate-yaml-key", lambda d: ["study", str(_write(d, "dup.yaml", GOOD_STUDY + "seed: 7\n")), "--out", str(d / "o")],
     "duplicate key 'seed'"),
    ("duplicate-key-inline", lambda d: ["evaluate", "--q", Q0, "--tolerance", "cylinder radius=0.5e-3 length=5e-3",
                                        "--wrench", "{type: fixed, type: direction}", "-m", "tolerance"], "duplicate key"),
    ("viewer-empty-host", lambda d: ["view", "--host", "", "--no-browser", "--exit-after-start"], "--host ''"),
    # limits before work
    ("limit-targets", lambda d: ["study", str(_write(d, "big.yaml", GRID % "{start: 0, stop: 1.0e+6, step: 1.0e-6}")),
                                 "--out", str(d / "o")], "limit of 100000"),
    ("limit-starts", lambda d: ["study", str(_write(d, "st.yaml", GOOD_STUDY.replace("starts: 8", "starts: 1000000000"))),
                                "--out", str(d / "o")], "search.starts"),
    ("limit-starts-task", lambda d: ["optimise", str(_write(d, "st2.yaml", GOOD_TASK.replace("starts: 12", "starts: 1000000000")))],
     "search.starts"),
    ("limit-stroke-steps", lambda d: ["study", str(_write(d, "sk.yaml", GOOD_STUDY + "task: {stroke: {depth: 0.005, step: 1.0e-9}}\n")),
                                      "--out", str(d / "o")], "stroke waypoints"),
    ("limit-workers", lambda d: ["study", str(_write(d, "wk.yaml", GOOD_STUDY)), "--out", str(d / "o"), "--workers", "100000"],
     "limit of 512"),
    ("limit-bootstrap", lambda d: ["validate", str(_write(d, "bs.csv", "m,perf\n" + "".join(f"{i},{i % 7}\n" for i in range(300)))),
                                   "--performance", "perf", "--boot", "100000"], "bootstrap size"),
    ("limit-flag-unknown", lambda d: ["--limit", "tragets=5", "compliance"], "did you mean 'targets'"),
    ("limit-flag-not-a-number", lambda d: ["compliance", "--limit", "targets=many"], "not a number"),
]


@pytest.mark.parametrize("argv_fn,fragment", [c[1:] for c in ISSUE15_CLI], ids=[c[0] for c in ISSUE15_CLI])
def test_cli_issue15_cases(tmp_path, capsys, argv_fn, fragment):
    argv = argv_fn(tmp_path)
    capsys.readouterr()  # what setting the case up printed (e.g. a first kernel compilation)
    test_cli_bad_input(tmp_path, capsys, lambda d: argv, fragment)
    assert not (tmp_path / "o" / "results.sqlite").exists()  # refused before the store


def test_huge_metric_name_is_not_echoed_whole(capsys):
    code = main(["evaluate", "--q", Q0, *DRILL_PROC, "-m", "x" * 5_000_000])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "unknown metric" in err
    assert len(err) < 1000


def test_bad_scheduler_creates_no_store(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["study", str(_write(tmp_path, "s.yaml", GOOD_STUDY)), "--out", str(out), "--scheduler", "banana",
                 "--no-progress"]) == 2
    assert "--scheduler 'banana'" in capsys.readouterr().err
    assert not out.exists()


def test_out_name_with_hash_on_the_cli(tmp_path, capsys):
    out = tmp_path / "run #2"
    assert main(["study", str(_write(tmp_path, "s.yaml", GOOD_STUDY)), "--out", str(out), "--workers", "1",
                 "--no-progress"]) == 0
    assert main(["study-export", str(out)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run #2", "s.yaml"]  # nothing stray


def test_workers_above_the_core_count_warn_and_are_capped(tmp_path, recwarn):
    from stiffopt.study import run_study, study_from_dict
    from stiffopt.study.evaluate import synthetic_evaluator
    from stiffopt.study.runner import default_workers

    import yaml

    s = study_from_dict(yaml.safe_load(GOOD_STUDY))
    info = run_study(s, tmp_path / "w", workers=64, evaluator=synthetic_evaluator, progress=False)
    assert info.workers == min(64, default_workers())
    if default_workers() < 64:
        assert any("--force-workers" in str(w.message) for w in recwarn.list)
    info = run_study(s, tmp_path / "w2", workers=3, evaluator=synthetic_evaluator, progress=False,
                     force_workers=True)
    assert info.workers == 3


def test_limits_are_raised_by_the_config_the_flag_and_python():
    import yaml

    from stiffopt import limits
    from stiffopt.study import study_from_dict

    big = yaml.safe_load(GRID % "{start: 0.0, stop: 0.2, step: 1.0e-6}")  # 200001 targets
    with pytest.raises(stiffopt.InputError, match="200001 is more than the limit of 100000"):
        study_from_dict(big)
    study_from_dict({**big, "limits": {"targets": 300_000}})  # validated, nothing generated
    with limits.raised(targets=300_000):
        study_from_dict(big)
    with pytest.raises(stiffopt.InputError, match="limit"):
        study_from_dict(big)  # the old limit is back
    with pytest.raises(stiffopt.InputError, match="did you mean 'targets'"):
        with limits.raised(target=5):
            pass


def test_limit_flag_raises_the_limit_for_one_command(tmp_path, capsys):
    cfg = _write(tmp_path, "st.yaml", GOOD_STUDY.replace("starts: 8", "starts: 200000"))
    assert main(["study", str(cfg), "--out", str(tmp_path / "o"), "--workers", "1"]) == 2
    assert "search.starts" in capsys.readouterr().err
    from stiffopt.cli import study_cmds as st  # the command's own name for run_study

    seen = {}
    real = st.run_study

    def fake(study, out, **kw):  # stop before the (long) optimisation
        seen["starts"] = study.spec.search.starts
        raise stiffopt.StoreError("stopped by the test")

    st.run_study = fake
    try:
        assert main(["--limit", "starts=300000", "study", str(cfg), "--out", str(tmp_path / "o")]) == 2
    finally:
        st.run_study = real
    assert seen == {"starts": 200000} and "stopped by the test" in capsys.readouterr().err


def test_wide_csv_header_is_checked_in_linear_time(tmp_path, capsys):
    """identify on a 100,000-column CSV (formerly an O(n^2) duplicate check that hung)."""
    header = "time," + ",".join(f"c{i}" for i in range(100_000))
    p = _write(tmp_path, "wide.csv", header + "\n" + "0," + ",".join("1" for _ in range(100_000)) + "\n")
    assert main(["identify", str(p)]) == 2
    assert "missing column(s) q_cmd_1" in capsys.readouterr().err
    p = _write(tmp_path, "dup.csv", "time," + ",".join(f"c{i % 50_000}" for i in range(100_000)) + "\n0\n")
    assert main(["identify", str(p)]) == 2
    assert "duplicate column(s) c0, c1" in capsys.readouterr().err


def test_csv_log_reader_memory_is_about_the_file_size(tmp_path):
    """The log is streamed: the peak Python allocation of read_log stays below ~2x the file
    (the old reader peaked at ~10x: every cell a Python string in a list of lists)."""
    import tracemalloc

    from stiffopt.identify.joint_logs import read_log
    from stiffopt.identify.synthetic_log import synthetic_log

    p = tmp_path / "log.csv"
    synthetic_log(seed=0).write_csv(p)
    size = p.stat().st_size
    tracemalloc.start()
    try:
        log = read_log(p)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert log.time.size > 1000 and size > 500_000
    assert peak < 2.0 * size, (peak, size)


ISSUE15_API = [
    ("compliance-strings", lambda r: r.compliance(["a"] * 7), stiffopt.InputError, "must be numbers"),
    ("compliance-dict", lambda r: r.compliance({"a": 1}), stiffopt.InputError, "dict"),
    ("compliance-ragged", lambda r: r.compliance([[0] * 7, [0] * 6]), stiffopt.ShapeError, "ragged"),
    ("compliance-complex", lambda r: r.compliance(np.zeros(7) + 0.1j), stiffopt.InputError, "complex"),
    ("fk-complex-list", lambda r: r.fk([0.1j] * 7), stiffopt.InputError, "complex"),
    ("batch-strings", lambda r: __import__("stiffopt.batch").batch.tolerance_metric(
        r, ["a"] * 7, np.eye(6), [0, 0, -50, 0, 0, 0]), stiffopt.InputError, "must be numbers"),
    ("batch-nan-q", lambda r: __import__("stiffopt.batch").batch.tolerance_metric(
        r, [np.nan] * 7, np.eye(6), [0, 0, -50, 0, 0, 0]), stiffopt.InputError, "NaN"),
    ("gchisq-empty-weights", lambda r: stiffopt.gchisq.cdf(1.0, [], [], []), stiffopt.ShapeError, "empty"),
    ("selection-string", lambda r: stiffopt.screw.selection_matrix(["x"]), stiffopt.InputError, "integers in 0..5"),
    ("selection-2-70", lambda r: stiffopt.screw.selection_matrix([2**70]), stiffopt.InputError, "integers in 0..5"),
    ("selection-half", lambda r: stiffopt.screw.selection_matrix([0.5]), stiffopt.InputError, "0.5"),
    ("cylinder-1e-200", lambda r: stiffopt.process.cylinder(radius=1e-200, length=5e-3), stiffopt.InputError, "range"),
    ("cylinder-1e308", lambda r: stiffopt.process.cylinder(radius=1e308, length=5e-3), stiffopt.InputError, "range"),
    ("search-seed-negative", lambda r: __import__("stiffopt.optimise").optimise.SearchOptions(seed=-1),
     stiffopt.InputError, "seed"),
    ("bootstrap-limit", lambda r: __import__("stiffopt.identify.validation").identify.validation.spearman(
        np.arange(3000.0), np.arange(3000.0) % 7, n_boot=10_000), stiffopt.errors.LimitError, "bootstrap size"),
    ("fixed-wrench-1e308", lambda r: stiffopt.process.FixedWrench(force=[0, 0, -1e308]), stiffopt.InputError,
     "not a process load"),
]


@pytest.mark.parametrize("fn,exc,fragment", [c[1:] for c in ISSUE15_API], ids=[c[0] for c in ISSUE15_API])
def test_api_issue15_cases(fn, exc, fragment):
    import stiffopt.gchisq  # noqa: F401
    import stiffopt.process  # noqa: F401
    import stiffopt.screw  # noqa: F401

    robot = stiffopt.load_robot("iiwa14")
    test_api_bad_input(lambda: fn(robot), exc, fragment)


def test_ctrl_c_under_dask_prints_one_line(tmp_path):
    """Ctrl-C (SIGINT to the whole group) under a local Dask cluster: exit 130 and one line, no
    worker tracebacks."""
    import os
    import signal
    import subprocess
    import sys
    import time

    pytest.importorskip("distributed")
    cfg = _write(tmp_path, "d.yaml", GOOD_STUDY.replace("starts: 8", "starts: 300").replace(
        "poses:\n", "poses:\n" + "".join(f"      - {{xyz: [{0.4 + 0.01 * i:.2f}, 0.10, 0.25], z_axis: [0, 0, -1]}}\n"
                                         for i in range(30))))
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-c", "from stiffopt.cli import run; run()", "study", str(cfg),
                          "--out", str(out), "--scheduler", "local", "--workers", "2", "--no-progress"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        if (out / "results.sqlite").exists() and any(out.glob(".dask-scratch*")):
            try:
                con = sqlite3.connect(f"file:{out / 'results.sqlite'}?mode=ro", uri=True)
                n = con.execute("SELECT COUNT(*) FROM results").fetchone()[0]
                con.close()
            except sqlite3.Error:
                n = 0
            if n >= 1:
                break
        time.sleep(0.1)
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    if p.returncode == 0:
        pytest.skip("the study finished before the interrupt")
    assert p.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning: ")]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err  # (was 60-100 lines)
    assert lines and "run the same command again to resume" in lines[-1], err
    assert len(lines) == 1, err


def test_runtime_warnings_never_print_next_to_the_error_line(capsys, monkeypatch):
    """Numerical RuntimeWarnings (overflow, invalid value) raised on the way to an error are not
    printed: the CLI's stderr is the one error line."""
    import warnings

    def noisy(*a, **k):
        warnings.warn("overflow encountered in multiply", RuntimeWarning)
        np.float64(1e308) * np.float64(10)  # a real numpy overflow warning
        raise stiffopt.InputError("--robot: the error")

    from stiffopt.cli import study_cmds  # the command's own name for it (imported at its top)

    monkeypatch.setattr(study_cmds, "load_study", noisy)
    assert main(["study", "x.yaml", "--out", "o"]) == 2
    err = capsys.readouterr().err
    assert err == "error: --robot: the error\n", err


def test_other_warnings_print_as_one_line(capsys, monkeypatch):
    import warnings

    def noisy(*a, **k):
        warnings.warn("a placeholder\ncompliance", UserWarning)
        raise stiffopt.InputError("the error")

    from stiffopt.cli import study_cmds  # the command's own name for it (imported at its top)

    monkeypatch.setattr(study_cmds, "load_study", noisy)
    assert main(["study", "x.yaml", "--out", "o"]) == 2
    assert capsys.readouterr().err == "warning: a placeholder compliance\nerror: the error\n"
