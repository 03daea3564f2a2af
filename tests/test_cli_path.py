"""``stiffopt path``: JSON output, --out files, the examples, bad input (exit 2, one line)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from stiffopt.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(capsys, args):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def _small(tmp_path, **path):
    d = yaml.safe_load((EXAMPLES / "milling_contour.yaml").read_text())
    d["path"]["waypoints"] = d["path"]["waypoints"][:5]
    d["path"].update(samples=6, refine_iters=3, **path)
    d["search"]["starts"] = 16
    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump(d))
    return f, d


def test_json_and_out(capsys, tmp_path):
    f, _ = _small(tmp_path)
    code, out, err = _run(capsys, ["path", str(f), "--json", "--out", str(tmp_path / "o")])
    assert code == 0, err
    d = json.loads(out)
    for k in ("q", "metric", "objective", "lower_bound", "naive", "max_joint_step", "reconfigurations"):
        assert k in d
    assert np.array(d["q"]).shape == (5, 7) and len(d["metric"]) == 5
    assert d["lower_bound"] <= d["objective"] <= d["naive"]
    assert d["max_joint_step"] <= 0.05 and d["reconfigurations"] == []
    assert (tmp_path / "o" / "joint_trajectory.yaml").exists()
    # the written files and the manifest of the files stiffopt wrote there
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == sorted([".stiffopt-files.json"] + [Path(p).name for p in d["files"]])


def test_table(capsys, tmp_path):
    f, _ = _small(tmp_path)
    code, out, err = _run(capsys, ["path", str(f)])
    assert code == 0, err
    assert "lower bound" in out and "naive path" in out and "one continuous motion" in out
    # the frame of the milling wrench is stated
    assert "path frame of each waypoint (x feed direction, y contour normal, z tool axis)" in " ".join(out.split())


@pytest.mark.parametrize("example", ["drill_pattern.yaml", "milling_contour.yaml"])
def test_examples_run(capsys, example):
    code, out, err = _run(capsys, ["path", str(EXAMPLES / example), "--json"])
    assert code == 0, err
    d = json.loads(out)
    assert d["continuous"] and d["lower_bound"] <= d["objective"]


def _bad(tmp_path, mutate, name="bad.yaml"):
    d = yaml.safe_load((EXAMPLES / "milling_contour.yaml").read_text())
    mutate(d)
    f = tmp_path / name
    f.write_text(yaml.safe_dump(d))
    return f


BAD = [
    (lambda d: d["path"].update(max_joint_stp=0.1), "path.max_joint_stp: unknown key; did you mean 'max_joint_step'"),
    (lambda d: d["path"].update(max_joint_step=-1), "path.max_joint_step"),
    (lambda d: d["path"].update(waypoints=d["path"]["waypoints"][:1]), "at least 2 waypoints"),
    (lambda d: d["path"].update(kind="welding"), "path.kind"),
    (lambda d: d["path"].update(stroke={"depth": 0.005}), "stroke applies to kind: drilling only"),
    (lambda d: d.update(objective="median"), "objective"),
    (lambda d: d["path"].update(reconfiguration_cost=-1), "path.reconfiguration_cost"),
    (lambda d: d["path"]["waypoints"][1].update(axis=[0, 0, 0]), "path.waypoints[1]: axis = [0.0, 0.0, 0.0] is zero"),
    (lambda d: d["path"]["waypoints"][1].update(xyz=[float("nan"), 0, 0.2]), "path.waypoints[1].xyz[0]: Input should be a finite number (got nan)"),
    (lambda d: d["path"]["waypoints"][2].update(axis=[0, float("inf"), -1]), "path.waypoints[2].axis[1]: Input should be a finite number"),
    (lambda d: d["path"].update(max_joint_step=0), "path.max_joint_step: Input should be greater than 0"),
    (lambda d: d["path"].update(max_joint_step=1e9), "path.max_joint_step: Input should be less than or equal to 3.14"),
    (lambda d: d["path"].update(feed_rate=0), "path.feed_rate: Input should be greater than 0"),
    (lambda d: d["path"].update(kind="drilling", waypoints=[*d["path"]["waypoints"][:2], d["path"]["waypoints"][1]]),
     "path.waypoints[2] = "),
    (lambda d: d["path"]["waypoints"].insert(2, {"xyz": [3.0, 0, 0.2], "axis": [0, 0, -1]}),
     "path waypoint 2 at [3.0, 0.0, 0.2] m is unreachable"),
    (lambda d: d["path"].update(kind="drilling", retract=-0.01), "path.retract"),
    (lambda d: d["path"]["waypoints"][1].update(wrench={"type": "fixd"}), "wrench"),
    (lambda d: d["path"].update(waypoints={"csv": "missing.csv"}), "missing.csv: file not found"),
    (lambda d: d["path"].update(waypoints=[d["path"]["waypoints"][0]] * 3), "coincides with waypoint 0"),
    (lambda d: d["path"].update(waypoints=[{"xyz": [3.0, 0, 0.2], "axis": [0, 0, -1]},
                                           {"xyz": [3.0, 0.01, 0.2], "axis": [0, 0, -1]}]),
     "waypoint 0 at [3.0, 0.0, 0.2] m is unreachable"),
]


@pytest.mark.parametrize("mutate,msg", BAD)
def test_bad_input_one_line(capsys, tmp_path, mutate, msg):
    f = _bad(tmp_path, mutate)
    code, out, err = _run(capsys, ["path", str(f)])
    assert code == 2
    assert err.startswith("error: bad.yaml") and err.count("\n") == 1, err
    assert msg in err, err


@pytest.mark.parametrize("text,msg", [
    ("x,y,z\n0,0,0\n", "header line 1 'x,y,z': missing ax,ay,az; expected the columns x,y,z,ax,ay,az"),
    ("x,y,z,ax,ay,az,w\n0,0,0,0,0,1,0\n", "unknown 'w'"),
    ("x,y,z,ax,ay,x\n0,0,0,0,0,1\n", "missing az; repeated x"),
    ("x,y,z,ax,ay,az\n0.5,0,0.2,0,0,-1\n0.5,0.01,oops,0,0,-1\n", "line 3, column z: 'oops' is not a finite number"),
    ("# c\nz,x,y,az,ay,ax\n0.2,0.5,0,-1,0,0\n\n0.2,nan,0,-1,0,0\n", "line 5, column x: 'nan' is not a finite number"),
    ("x,y,z,ax,ay,az\n0.5,0,0.2,0,0,-1\n0.5,0.01,0.2,inf,0,0\n", "line 3, column ax: 'inf' is not a finite number"),
    ("x,y,z,ax,ay,az\n0.5,0,0.2,0,0,-1\n0.5,0.01,0.2,0,0,0\n", "line 3: axis (ax, ay, az) must be non-zero"),
    ("x,y,z,ax,ay,az\n0.5,0,0.2,0,0,-1\n", "at least 2 waypoints"),
    ("x,y,z,ax,ay,az\n0.5,0,0.2,0,0,-1\n0.5,0.01,0.2,0,0\n", "line 3 has 5 values"),
    ("", "empty file"),
    ("# only a comment\n\n", "no header"),
])
def test_bad_csv_one_line(capsys, tmp_path, text, msg):
    (tmp_path / "wp.csv").write_text(text)
    f = _bad(tmp_path, lambda d: d["path"].update(waypoints={"csv": "wp.csv"}))
    code, out, err = _run(capsys, ["path", str(f)])
    assert code == 2 and err.count("\n") == 1, err
    assert msg in err, err


def test_missing_file(capsys, tmp_path):
    code, _, err = _run(capsys, ["path", str(tmp_path / "nope.yaml")])
    assert code == 2 and err.count("\n") == 1


def test_out_is_a_file(capsys, tmp_path):
    f, _ = _small(tmp_path)
    (tmp_path / "o").write_text("x")
    code, _, err = _run(capsys, ["path", str(f), "--out", str(tmp_path / "o")])
    assert code == 2 and err.count("\n") == 1 and "is a file, not a folder" in err


def test_csv_folder_and_binary(capsys, tmp_path):
    (tmp_path / "wp.csv").mkdir()
    f = _bad(tmp_path, lambda d: d["path"].update(waypoints={"csv": "wp.csv"}))
    code, _, err = _run(capsys, ["path", str(f)])
    assert code == 2 and err.count("\n") == 1 and "is a folder, not a file" in err
    (tmp_path / "wp.csv").rmdir()
    (tmp_path / "wp.csv").write_bytes(b"\xff\xfe\x00binary")
    code, _, err = _run(capsys, ["path", str(f)])
    assert code == 2 and err.count("\n") == 1 and "not UTF-8 text" in err


def test_study_records_the_waypoint_csv(tmp_path):
    """A study path target reading a CSV records its hash, so a changed file refuses resume."""
    from stiffopt.fileio import record_inputs
    from stiffopt.path.spec import read_waypoint_csv

    (tmp_path / "wp.csv").write_text("x,y,z,ax,ay,az\n0,0,0,0,0,-1\n0.01,0,0,0,0,-1\n")
    with record_inputs() as rec:
        read_waypoint_csv(tmp_path / "wp.csv")
    assert list(rec) == [str((tmp_path / "wp.csv").resolve())]
