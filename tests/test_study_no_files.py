"""A study's evaluator carries everything it needs: built once from the config (robot URDF with a
mesh link, compliance file, mesh obstacle, a workpiece mesh obstacle, a tool mesh, path waypoints
from a CSV file), pickled as for a Dask worker and evaluated after the config's folder is renamed
away, it gives the results it gives in place."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import yaml

import stiffopt
from stiffopt.study import load_study
from stiffopt.study.evaluate import optimise_evaluator
from stiffopt.study.runner import Payload, _check_buildable, make_jobs

IIWA = Path(stiffopt.__file__).parent / "robots" / "kuka_iiwa_14"


def _folder(d: Path) -> Path:
    import trimesh

    (d / "robot").mkdir(parents=True)
    trimesh.creation.cylinder(radius=0.075, height=0.2045, sections=16).export(d / "robot" / "link3.stl")
    urdf = (IIWA / "iiwa14.urdf").read_text().replace(
        '<cylinder radius="0.075" length="0.2045"/>', f'<mesh filename="{d / "robot" / "link3.stl"}"/>')
    (d / "robot" / "r.urdf").write_text(urdf)
    comp = yaml.safe_load((IIWA / "compliance.yaml").read_text())
    (d / "robot" / "c.yaml").write_text(yaml.safe_dump(comp))
    trimesh.creation.box((0.1, 0.1, 0.1)).export(d / "block.stl")
    trimesh.creation.box((0.12, 0.08, 0.06)).export(d / "vice.stl")
    trimesh.creation.cylinder(radius=0.02, height=0.15, sections=12).export(d / "drill.stl")
    (d / "holes.csv").write_text("x,y,z,ax,ay,az\n-0.01,0,0,0,0,-1\n0,0,0,0,0,-1\n0.01,0,0,0,0,-1\n")
    cfg = {
        "name": "files", "seed": 1,
        "robot": {"urdf": "robot/r.urdf", "tip": "iiwa_link_ee", "joint_compliance": "robot/c.yaml",
                  "tool": {"xyz": [0, 0, 0.2]}},
        "process": {"tolerance": {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3},
                    "wrench": {"type": "fixed", "force": [0, 0, -50]}},
        "metrics": ["tolerance", "axial_compliance"],
        "obstacles": [{"type": "mesh", "name": "block", "file": "block.stl", "xyz": [0.5, 0.5, 0.1]}],
        "search": {"starts": 8, "refine": 2, "refine_iters": 5, "self_collision": False,
                   "tool_radius": None, "tool_mesh": "drill.stl", "tip_allowance": 0.0},
        "targets": [
            {"type": "workpiece", "holes": {"count": 2, "spacing": 0.01},
             "positions": {"x": [0.5, 0.6], "y": [0.0], "z": 0.0},
             "orientations": [{"name": "h", "xyz": [0, 0, 0.1]}],
             "obstacles": [{"type": "mesh", "name": "vice", "file": "vice.stl", "xyz": [0, 0, -0.04]}]},
            {"type": "path", "name": "row", "path": {"kind": "drilling", "max_joint_step": 0.2, "samples": 4,
                                                     "refine_iters": 1, "waypoints": {"csv": "holes.csv"}},
             "positions": {"x": [0.55], "y": 0.2, "z": 0.0},
             "orientations": [{"name": "h", "xyz": [0, 0, 0.1]}]},
        ],
    }
    (d / "study.yaml").write_text(yaml.safe_dump(cfg))
    return d / "study.yaml"


def test_evaluator_needs_no_file_of_the_config_folder(tmp_path):
    cfg = _folder(tmp_path / "study")
    study = load_study(cfg)
    targets = study.targets()
    assert set(targets.source_types) == {"workpiece", "path"}
    jobs = make_jobs(study, targets, range(len(targets)))
    in_place = [_check_buildable(study, optimise_evaluator).evaluate(j) for j in jobs]
    assert any(r.reached for r in in_place)

    prepared = _check_buildable(study, optimise_evaluator)  # as run_study: built before any task
    payload = pickle.loads(pickle.dumps(prepared.payload()))  # as sent to a Dask worker
    cfg.parent.rename(tmp_path / "gone")
    ev = payload.evaluator()
    away = [ev(j) for j in jobs]
    assert away == in_place
    ctx = ev.__self__
    assert ctx.tool_mesh is not None and ctx.tool_mesh.kind == "mesh"
    assert np.allclose(ctx.path_waypoints[1][1], [0, 0, -1])


def test_a_missing_tool_mesh_fails_when_the_study_is_built(tmp_path):
    from stiffopt.errors import StiffoptError

    cfg = _folder(tmp_path / "study")
    (cfg.parent / "drill.stl").unlink()
    with pytest.raises(StiffoptError, match="drill.stl"):
        _check_buildable(load_study(cfg), optimise_evaluator)
