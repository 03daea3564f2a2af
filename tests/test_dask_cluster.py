"""Studies on a real Dask cluster: a ``dask scheduler`` and ``dask worker`` processes started in
their own folders (tests/dask_cluster.py), sharing no files with the client. The study's robot is
a URDF with a mesh collision link, its joint compliances a file and one obstacle a mesh, all in
the config's folder; that folder is renamed away before the first task is submitted, so a worker
that opened any client path would fail. Results equal the serial run's; a worker SIGKILLed
mid-study is survived; a worker of another stiffopt version is refused in one line."""

from __future__ import annotations

import json
import re
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import stiffopt
from stiffopt.errors import IncompatibleError
from stiffopt.study import load_study, run_study
from stiffopt.study import runner
from stiffopt.study.store import STORE_NAME

sys.path.insert(0, str(Path(__file__).parent))
from dask_cluster import DaskCluster  # noqa: E402

pytestmark = pytest.mark.slow

IIWA = Path(stiffopt.__file__).parent / "robots" / "kuka_iiwa_14"

STUDY = """\
name: dask-cluster
seed: 5
robot:
  urdf: robot/iiwa_mesh.urdf
  tip: iiwa_link_ee
  joint_compliance: robot/compliance.yaml
  tool: {xyz: [0, 0, 0.2]}
process:
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
  wrench: {type: gaussian, mean: [0, 0, -50, 0, 0, 0], std: [0, 0, 5, 0, 0, 0]}
metrics: [tolerance, axial_compliance]
compare: optimise
obstacles:
  - {type: plane, name: floor}
  - {type: mesh, name: block, file: meshes/block.stl, xyz: [0.55, 0.45, 0.1]}
search: {starts: 10, refine: 2, refine_iters: 8, self_collision: false, tool_radius: 0.03}
neighbour_seeding: {enabled: true, radius: 0.15, max_neighbours: 2}
targets:
  - type: grid
    x: {start: 0.4, stop: 0.7, step: 0.1}
    y: [-0.2, 0.2]
    z: 0.25
    orientations: [{name: down, z_axis: [0, 0, -1]}, {name: forward, z_axis: [1, 0, 0]}]
"""


def _make_config(d: Path) -> Path:
    """The study folder: URDF (link 3's collision a mesh file), compliance file, obstacle mesh."""
    import trimesh

    (d / "robot" / "meshes").mkdir(parents=True)
    (d / "meshes").mkdir()
    cyl = trimesh.creation.cylinder(radius=0.075, height=0.2045, sections=24)
    cyl.export(d / "robot" / "meshes" / "link3.stl")
    urdf = (IIWA / "iiwa14.urdf").read_text()
    old = '<cylinder radius="0.075" length="0.2045"/>'
    assert urdf.count(old) >= 1
    urdf = urdf.replace(old, f'<mesh filename="{d / "robot" / "meshes" / "link3.stl"}"/>')  # visual and collision
    (d / "robot" / "iiwa_mesh.urdf").write_text(urdf)
    import yaml

    comp = yaml.safe_load((IIWA / "compliance.yaml").read_text())
    comp["joint_compliance"] = {k: 1.25 * float(v) for k, v in comp["joint_compliance"].items()}
    (d / "robot" / "compliance.yaml").write_text(yaml.safe_dump(comp))
    trimesh.creation.box((0.2, 0.2, 0.2)).export(d / "meshes" / "block.stl")
    (d / "study.yaml").write_text(STUDY)
    return d / "study.yaml"


def _rows(out):
    con = sqlite3.connect(Path(out) / STORE_NAME)
    rows = con.execute("SELECT target, reached, best_metric, worst_metric, data FROM results "
                       "ORDER BY target").fetchall()
    seeding = con.execute("SELECT * FROM seeding ORDER BY 1, 2").fetchall()
    con.close()
    return [(t, r, b, w, json.loads(d)) for t, r, b, w, d in rows], seeding


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """The study (loaded from its folder), the serial reference, and a running 2-worker cluster."""
    root = tmp_path_factory.mktemp("dask")
    cfg = _make_config(root / "client" / "study_folder")
    study = load_study(cfg)
    ref = root / "client" / "ref"
    info = run_study(study, ref, workers=1, progress=False)
    assert info.computed == 16
    rows, seeding = _rows(ref)
    assert any(r[1] for r in rows)  # some targets reached
    with DaskCluster(root / "cluster", workers=2, deadline=900) as cluster:
        yield root, cfg, study, _rows(ref), cluster


class _HideFolder:
    """Rename the study folder away while tasks run (restored afterwards)."""

    def __init__(self, folder: Path, monkeypatch) -> None:
        self.folder, self.moved = folder, folder.with_name(folder.name + ".gone")
        orig = runner._run_dask

        def wrapped(*a, **kw):
            if self.folder.exists():
                self.folder.rename(self.moved)
            return orig(*a, **kw)

        monkeypatch.setattr(runner, "_run_dask", wrapped)

    def restore(self) -> None:
        if self.moved.exists():
            self.moved.rename(self.folder)


def test_real_cluster_in_other_folders_equals_the_serial_run(setup, monkeypatch):
    root, cfg, study, ref, cluster = setup
    hide = _HideFolder(cfg.parent, monkeypatch)
    out = root / "client" / "dask"
    try:
        info = run_study(study, out, scheduler=cluster.address, progress=False, chunk_size=2)
        assert not cfg.parent.exists()  # the workers ran without the config's folder
    finally:
        hide.restore()
    assert info.backend == "dask" and info.computed == 16
    assert info.seeding is not None and info.seeding["processed"] > 0
    got = _rows(out)
    assert got[0] == ref[0]  # every target, every metric, every configuration: bit-identical
    assert got[1] == ref[1]  # the neighbour-seeding pass too
    # the mesh link, the mesh obstacle and the compliance file were used (not defaults)
    robot = load_results_robot(root / "client" / "ref")
    assert any(go.meshPath.endswith("link3.stl") for go in robot.collision_model.geometryObjects)
    assert np.isclose(robot.joint_compliance[0], 1.25 * 80e-6)
    # nothing was written into the workers' or the scheduler's folder except their own files
    for w in (root / "cluster").glob("worker-*"):
        assert not list(w.rglob("*.sqlite")) and not list(w.rglob("*.stl"))


def load_results_robot(out):
    from stiffopt.study import load_results

    return load_results(out).build_robot()


def test_a_worker_killed_mid_study_is_survived(setup, monkeypatch):
    import os
    import signal

    root, cfg, study, ref, cluster = setup
    out = root / "client" / "killed"
    pids = cluster.worker_pids()
    assert len(pids) == 2
    victim = sorted(pids.items())[0]
    killed = []
    committed_before_kill = []

    def kill_one(results):
        if not killed:
            committed_before_kill.extend(r.target for r in results)
            os.kill(victim[1], signal.SIGKILL)  # the worker process (its nanny restarts it)
            killed.append(victim[0])

    info = run_study(study, out, scheduler=cluster.address, progress=False, chunk_size=1,
                     on_results=kill_one)
    assert killed and info.computed == 16
    got = _rows(out)
    assert [r[0] for r in got[0]] == list(range(16))  # nothing lost, nothing twice
    assert got[0] == ref[0] and got[1] == ref[1]
    assert set(committed_before_kill) <= {r[0] for r in got[0]}
    cluster.wait_for_workers(2)  # the nanny brought the worker back


def test_worker_of_another_stiffopt_version_is_refused(setup, tmp_path):
    root, cfg, study, ref, cluster = setup
    # a worker whose stiffopt reports another version (installed elsewhere, say)
    pre = tmp_path / "other_version.py"
    pre.write_text("import stiffopt\nstiffopt.__version__ = '0.0.0+other'\n")
    with DaskCluster(tmp_path / "c2", workers=1, preload=pre, deadline=300) as other:
        r = subprocess.run([str(Path(sys.executable).with_name("stiffopt")), "study", str(cfg),
                            "--out", str(tmp_path / "out"), "--scheduler", other.address, "--no-progress"],
                           capture_output=True, text=True, timeout=240)
        assert r.returncode == 2, r.stdout + r.stderr
        err = r.stderr.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert re.search(r"Dask worker tcp://127\.0\.0\.1:\d+ runs stiffopt 0\.0\.0\+other", err), err
        assert f"the client stiffopt {stiffopt.__version__}" in err
        # a worker that joins later is refused by its first task
        s1 = runner.Payload.of(lambda job: {})
        with other.client() as c:
            fut = c.submit(runner._dask_chunk, s1, [], pure=False)
            with pytest.raises(IncompatibleError, match="runs stiffopt 0.0.0"):
                fut.result(timeout=120)


def test_payload_check_names_both_versions():
    p = runner.Payload.of(lambda job: {"target": job})
    p.check()  # same versions: no error
    other = runner.Payload(p.key, p.data, "9.9.9", p.python_version)
    with pytest.raises(IncompatibleError, match=rf"runs stiffopt {re.escape(stiffopt.__version__)} .* "
                                                r"the client stiffopt 9\.9\.9"):
        other.check("tcp://127.0.0.1:1")
    assert other.evaluator()(3) == {"target": 3}


def test_scheduler_without_workers_is_a_one_line_error(tmp_path):
    from stiffopt.errors import InputError

    with DaskCluster(tmp_path / "c0", workers=0, deadline=120) as empty:
        p = runner.Payload.of(lambda job: {})
        with pytest.raises(InputError, match=r"no Dask worker connected within 2 s") as exc:
            with runner._dask_session(empty.address, 1, p, None, None, wait_s=2):
                pass
        assert "\n" not in str(exc.value)
