"""``stiffopt study`` and ``stiffopt study-export`` in-process: exit codes, output, bad input."""

import csv
import sqlite3

import pytest

from stiffopt.cli import main

TINY = """\
name: cli tiny
seed: 1
robot: {name: iiwa14, tool: {xyz: [0, 0, 0.2]}}
process:
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
  wrench: {type: gaussian, mean: [0, 0, -50, 0, 0, 0], std: [0, 0, 5, 0, 0, 0]}
metrics: [tolerance, translational_isometry]
compare: evaluate
obstacles: [{type: plane, name: floor}]
search: {starts: 12, refine: 2, refine_iters: 10, self_collision: false}
targets:
  - type: list
    poses:
      - {xyz: [0.55, 0.10, 0.25], z_axis: [0, 0, -1]}
      - {xyz: [0.60, -0.20, 0.20], z_axis: [0, 0, -1]}
      - {xyz: [3.00, 0.00, 0.30], z_axis: [0, 0, -1]}
"""


def _run(capsys, *args):
    code = main(list(map(str, args)))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture()
def cfg(tmp_path):
    p = tmp_path / "tiny.yaml"
    p.write_text(TINY)
    return p


def test_study_runs_resumes_and_exports(cfg, tmp_path, capsys):
    out = tmp_path / "res"
    code, stdout, err = _run(capsys, "study", cfg, "--out", out, "--workers", "1", "--no-progress")
    assert code == 0, err
    assert "tolerance*" in stdout and "* primary metric" in stdout and "reach %" in stdout
    assert "unit" in stdout and "within" in stdout and max(len(x) for x in stdout.splitlines()) <= 80
    assert "66.7" in stdout  # 2 of 3 targets reachable (the third is 3 m away)
    assert "recommended placement" in stdout
    assert "3 targets computed, 0 resumed" in stdout
    for f in ("results.sqlite", "results.csv", "report/index.html", "report/heatmap_tolerance.png",
              "report/metric_comparison.png", "report/recommended.json"):
        assert (out / f).is_file(), f
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [r["reached"] for r in rows] == ["1", "1", "0"]
    assert "iiwa_joint_7" in rows[0] and rows[2]["iiwa_joint_7"] == ""
    assert not any(k.startswith("best_probability_within") for k in rows[0])  # no covariance: no column
    # the same command again: nothing recomputed
    code, stdout, err = _run(capsys, "study", cfg, "--out", out, "--workers", "1", "--no-progress")
    assert code == 0 and "0 targets computed, 3 resumed" in stdout
    (out / "results.csv").unlink()
    code, stdout, err = _run(capsys, "study-export", out)
    assert code == 0 and (out / "results.csv").is_file()


def test_changed_config_refused_then_new(cfg, tmp_path, capsys):
    out = tmp_path / "res"
    assert _run(capsys, "study", cfg, "--out", out, "--workers", "1", "--no-progress")[0] == 0
    code, stdout, err = _run(capsys, "study", cfg, "--out", out, "--seed", "7", "--no-progress")
    assert code == 2
    assert err.startswith("error: ") and "another config" in err and "--new" in err
    assert "seed: 1 -> 7" in err  # names what changed
    assert len(err.strip().splitlines()) == 1
    code, stdout, err = _run(capsys, "study", cfg, "--out", out, "--seed", "7", "--new", "--workers", "1",
                             "--no-progress")
    assert code == 0 and "3 targets computed" in stdout


@pytest.mark.parametrize("text,needle", [
    ("name: x\nmetrics: [tolerance\n", "malformed YAML at line"),
    ("", "is empty"),
    (TINY.replace("metrics:", "metircs:"), "metircs: unknown key; did you mean 'metrics'"),
    (TINY.replace("    poses:", "    pose:"), "targets[0].pose: unknown key; did you mean 'poses'"),
    (TINY.replace("metrics: [tolerance,", "metrics: [tolerence,"), "tolerence"),
    (TINY.replace("- type: list", "- type: lits"), "unknown target type 'lits'; did you mean 'list'"),
    (TINY.replace("""    poses:
      - {xyz: [0.55, 0.10, 0.25], z_axis: [0, 0, -1]}
      - {xyz: [0.60, -0.20, 0.20], z_axis: [0, 0, -1]}
      - {xyz: [3.00, 0.00, 0.30], z_axis: [0, 0, -1]}""", "    poses: []"), "yields no target"),
    (TINY.replace("starts: 12", "strats: 12"), "strats"),
])
def test_bad_config_one_line_exit_2_no_store(tmp_path, capsys, text, needle):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    out = tmp_path / "res"
    code, stdout, err = _run(capsys, "study", p, "--out", out, "--no-progress")
    assert code == 2
    assert err.startswith("error: ") and needle in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (out / "results.sqlite").exists()  # never a half-written store


def test_unknown_metric_suggests(tmp_path, capsys):
    p = tmp_path / "bad.yaml"
    p.write_text(TINY.replace("metrics: [tolerance,", "metrics: [tolerence,"))
    code, _, err = _run(capsys, "study", p, "--out", tmp_path / "r", "--no-progress")
    assert code == 2 and "did you mean 'tolerance'" in err


@pytest.mark.parametrize("content", [b"this is not a database at all" * 20, b"SQLite format 3\x00" + b"\x00" * 200])
def test_corrupt_results_file_exit_2_untouched(cfg, tmp_path, capsys, content):
    out = tmp_path / "res"
    out.mkdir()
    (out / "results.sqlite").write_bytes(content)
    code, _, err = _run(capsys, "study", cfg, "--out", out, "--no-progress")
    assert code == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1
    assert "results.sqlite" in err
    assert (out / "results.sqlite").read_bytes() == content
    code, _, err = _run(capsys, "study-export", out)
    assert code == 2 and err.startswith("error: ")


def test_foreign_sqlite_exit_2(cfg, tmp_path, capsys):
    out = tmp_path / "res"
    out.mkdir()
    con = sqlite3.connect(out / "results.sqlite")
    con.execute("CREATE TABLE results (a, b)")
    con.commit()
    con.close()
    code, _, err = _run(capsys, "study", cfg, "--out", out, "--no-progress")
    assert code == 2 and "not a stiffopt study store" in err


def test_unreachable_only_study_clear_message_valid_store_and_report(tmp_path, capsys):
    p = tmp_path / "far.yaml"
    p.write_text(TINY.replace("""      - {xyz: [0.55, 0.10, 0.25], z_axis: [0, 0, -1]}
      - {xyz: [0.60, -0.20, 0.20], z_axis: [0, 0, -1]}
""", ""))
    out = tmp_path / "res"
    code, stdout, err = _run(capsys, "study", p, "--out", out, "--workers", "1", "--no-progress")
    assert code == 2
    assert err.startswith("error: no target of the study is reachable (1 targets)")
    assert len(err.strip().splitlines()) == 1
    assert (out / "report" / "index.html").is_file() and (out / "results.csv").is_file()
    from stiffopt.study import load_results

    res = load_results(out)
    assert res.complete and not res.reached.any()


def test_missing_config_and_export_of_nothing(tmp_path, capsys):
    code, _, err = _run(capsys, "study", tmp_path / "nope.yaml", "--out", tmp_path / "r")
    assert code == 2 and "does not exist" in err
    code, _, err = _run(capsys, "study-export", tmp_path / "empty")
    assert code == 2 and "no results store" in err


def test_mesh_study_end_to_end(tmp_path, capsys):
    import trimesh

    plate = trimesh.creation.box(extents=[0.2, 0.2, 0.01])
    (tmp_path / "parts").mkdir()
    plate.export(tmp_path / "parts" / "plate.stl")
    p = tmp_path / "mesh.yaml"
    p.write_text(TINY.split("targets:")[0] + "targets:\n"
                 "  - {type: mesh, file: parts/plate.stl, count: 6, seed: 2, pose: {xyz: [0.55, 0.0, 0.3]}}\n")
    out = tmp_path / "res"
    code, stdout, err = _run(capsys, "study", p, "--out", out, "--workers", "1", "--no-progress")
    from stiffopt.study import load_results

    res = load_results(out)
    assert res.complete and res.n_targets == 6
    assert code == 0, err
    import numpy as np

    # targets on the plate's top face are drilled downwards and reachable
    top = np.isclose(res.T_base_target[:, 2, 3], 0.305, atol=1e-6)
    assert top.any() and np.allclose(res.T_base_target[top, :3, 2], [0, 0, -1], atol=1e-6)
    assert res.reached[top].all()


def test_study_with_a_feed_stroke(tmp_path, capsys):
    p = tmp_path / "stroke.yaml"
    text = TINY.replace("compare: evaluate\n", "compare: evaluate\ntask: {stroke: {depth: 0.005, step: 0.0025}}\n")
    p.write_text(text.split("    poses:")[0] + "    poses:\n      - {xyz: [0.55, 0.10, 0.25], z_axis: [0, 0, -1]}\n")
    out = tmp_path / "res"
    code, stdout, err = _run(capsys, "study", p, "--out", out, "--workers", "1", "--no-progress")
    assert code == 0, err
    from stiffopt.study import load_results

    res = load_results(out)
    assert res.reached[0]
    # with a stroke the reported value is the worst over the feed: never below the entry-point value
    import numpy as np

    robot = res.build_robot()
    from stiffopt.metrics import get_metric
    from stiffopt.process import Process

    m = get_metric("tolerance")
    proc = Process.from_spec(res.config["process"])
    at_entry = float(m.evaluate(robot, res.metrics["tolerance"].q_best[0], proc))
    assert res.best_metric[0] >= at_entry - 1e-12
    # and it is the worst over the waypoints: evaluate them by moving the TCP target along the axis
    from stiffopt.optimise import Stroke, Task, evaluate_stroke

    task = Task(res.T_base_target[0], stroke=Stroke(depth=0.005, step=0.0025))
    sr = evaluate_stroke(robot, task, res.metrics["tolerance"].q_best[0], m, proc)
    assert sr.feasible and res.best_metric[0] == pytest.approx(np.max(sr.metric), rel=1e-9)
