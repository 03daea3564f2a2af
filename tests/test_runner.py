"""Study runner: backends and worker counts agree, resume after interruption (including SIGKILL at
random points), one process per store, other config/version detected."""

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from stiffopt.errors import StoreError
from stiffopt.study import load_results, load_study, run_study, study_from_dict
from stiffopt.study.evaluate import synthetic_evaluator, target_seed
from stiffopt.study.store import STORE_NAME, ResultsStore

SYNTH = {
    "name": "synthetic",
    "seed": 11,
    "process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                "wrench": {"type": "fixed", "force": [0, 0, -50]}},
    "metrics": ["tolerance", "axial_compliance"],
    "targets": [{"type": "workpiece", "holes": {"count": 3, "spacing": 0.01},
                 "positions": {"x": {"start": 0.3, "stop": 1.0, "step": 0.1}, "y": [0.0, 0.3]},
                 "orientations": [{"name": "h", "xyz": [0, 0, 0.1]},
                                  {"name": "v", "rpy": [1.5707963267948966, 0, 0], "xyz": [0, 0, 0.15]}]}],
}

TINY = """\
name: tiny
seed: 3
robot: {name: iiwa14, tool: {xyz: [0, 0, 0.2]}}
process:
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
  wrench: {type: gaussian, mean: [0, 0, -50, 0, 0, 0], std: [0, 0, 5, 0, 0, 0]}
metrics: [tolerance, axial_compliance]
compare: optimise
obstacles: [{type: plane, name: floor}]
search: {starts: 12, refine: 2, refine_iters: 10, self_collision: false}
robust: {samples: 3, candidates: 2}
targets:
  - type: grid
    x: {start: 0.4, stop: 0.7, step: 0.1}
    y: [-0.2, 0.2]
    z: 0.2
    orientations: [{name: down, z_axis: [0, 0, -1]}, {name: forward, z_axis: [1, 0, 0]}]
"""


def _rows(out):
    """The stored results, without the wall-clock column."""
    con = sqlite3.connect(Path(out) / STORE_NAME)
    rows = con.execute("SELECT target, reached, best_metric, worst_metric, data FROM results "
                       "ORDER BY target").fetchall()
    con.close()
    return [(t, r, b, w, json.loads(d)) for t, r, b, w, d in rows]


def _synth():
    return study_from_dict(SYNTH)


def _robust(out):
    """The misplacement test's stored re-optimisations (the recommendation's stage)."""
    con = sqlite3.connect(out / "results.sqlite")
    rows = con.execute("SELECT key, data FROM robust ORDER BY key").fetchall()
    con.close()
    return [(k, json.loads(d)) for k, d in rows]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    (d / "tiny.yaml").write_text(TINY)
    study = load_study(d / "tiny.yaml")
    ref = d / "ref"
    run_study(study, ref, workers=1, progress=False)
    return d, study, _rows(ref)


def test_seed_per_target_depends_on_study_seed_and_index_only():
    assert target_seed(0, 5) == target_seed(0, 5)
    assert len({target_seed(0, i) for i in range(100)}) == 100
    assert target_seed(1, 5) != target_seed(0, 5)


def test_synthetic_backends_and_worker_counts_agree(tmp_path):
    s = _synth()
    run_study(s, tmp_path / "one", workers=1, evaluator=synthetic_evaluator, progress=False)
    run_study(s, tmp_path / "pool", workers=2, evaluator=synthetic_evaluator, progress=False, chunk_size=3)
    import logging

    from distributed import LocalCluster

    # a running scheduler given by address, as with --scheduler tcp://host:8786
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      host="127.0.0.1", silence_logs=logging.ERROR) as cluster:
        info = run_study(s, tmp_path / "dask", workers=2, scheduler=cluster.scheduler_address,
                         evaluator=synthetic_evaluator, progress=False)
    assert info.backend == "dask"
    ref = _rows(tmp_path / "one")
    assert len(ref) == len(s.targets()) == 96
    assert _rows(tmp_path / "pool") == ref
    assert _rows(tmp_path / "dask") == ref
    # the recommendation's stage too (run on the same backends, with a kept-open pool / client)
    rref = _robust(tmp_path / "one")
    assert rref and _robust(tmp_path / "pool") == rref and _robust(tmp_path / "dask") == rref


def test_real_optimiser_same_results_serial_and_pool(tiny, tmp_path):
    d, study, ref = tiny
    info = run_study(study, tmp_path / "pool", workers=2, progress=False, chunk_size=1)
    assert info.backend == "process-pool" and info.computed == 16
    assert _rows(tmp_path / "pool") == ref
    assert _robust(tmp_path / "pool") == _robust(d / "ref")
    res = load_results(tmp_path / "pool")
    assert res.joint_names[0] == "iiwa_joint_1" and res.complete
    assert res.reached.any()
    # the best configuration does reach its target: fk(q_best) puts the TCP on the hole axis
    robot = res.build_robot()
    assert np.allclose(robot.T_flange_tcp[:3, 3], [0, 0, 0.2])
    for t in np.flatnonzero(res.reached):
        T = robot.fk(res.metrics["tolerance"].q_best[t])
        assert np.allclose(T[:3, 3], res.T_base_target[t, :3, 3], atol=1e-5)
        assert np.allclose(T[:3, 2], res.T_base_target[t, :3, 2], atol=1e-5)
        assert res.best_metric[t] <= res.worst_metric[t] + 1e-12


def test_dask_local_cluster_equals_serial_with_the_optimiser(tiny, tmp_path):
    d, study, ref = tiny
    run_study(study, tmp_path / "dask", workers=2, scheduler="local", progress=False)
    assert _rows(tmp_path / "dask") == ref
    assert _robust(tmp_path / "dask") == _robust(d / "ref")  # the misplacement test on Dask too


class _Stop(Exception):
    pass


def test_resume_after_interruption_neither_recomputes_nor_loses(tmp_path):
    s = _synth()
    ref_dir = tmp_path / "ref"
    run_study(s, ref_dir, workers=1, evaluator=synthetic_evaluator, progress=False)
    seen = []

    def stop_after_10(results):
        seen.extend(r.target for r in results)
        if len(seen) >= 10:
            raise _Stop

    out = tmp_path / "out"
    with pytest.raises(_Stop):
        run_study(s, out, workers=1, evaluator=synthetic_evaluator, progress=False, chunk_size=2,
                  on_results=stop_after_10)
    assert len(_rows(out)) == 10
    info = run_study(s, out, workers=2, evaluator=synthetic_evaluator, progress=False)
    assert info.skipped == 10 and info.computed == 86
    assert _rows(out) == _rows(ref_dir)
    info = run_study(s, out, workers=2, evaluator=synthetic_evaluator, progress=False)
    assert info.computed == 0 and info.backend == "none"


def test_keyboard_interrupt_in_pool_keeps_finished_targets(tmp_path):
    s = _synth()
    n = []

    def ctrl_c(results):
        n.extend(results)
        if len(n) >= 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(s, tmp_path, workers=2, evaluator=synthetic_evaluator, progress=False, chunk_size=2,
                  on_results=ctrl_c)
    kept = _rows(tmp_path)
    assert len(kept) == 6
    info = run_study(s, tmp_path, workers=2, evaluator=synthetic_evaluator, progress=False)
    assert info.skipped == 6 and info.computed == 90 and len(_rows(tmp_path)) == 96


def _stiffopt_cmd():
    exe = Path(sys.executable).with_name("stiffopt")
    return [str(exe)] if exe.exists() else [sys.executable, "-c", "from stiffopt.cli import run; run()"]


@pytest.fixture(scope="module")
def killable(tmp_path_factory):
    """A tiny study with enough targets (36) that a run lasts a few seconds."""
    d = tmp_path_factory.mktemp("kill")
    text = TINY.replace("x: {start: 0.4, stop: 0.7, step: 0.1}", "x: {start: 0.4, stop: 0.65, step: 0.05}")
    text = text.replace("y: [-0.2, 0.2]", "y: [-0.2, 0.0, 0.2]")
    (d / "kill.yaml").write_text(text)
    study = load_study(d / "kill.yaml")
    assert len(study.targets()) == 36
    run_study(study, d / "ref", workers=1, progress=False)
    return d, _rows(d / "ref")


def test_sigkill_at_random_points_then_resume_matches_uninterrupted(killable):
    d, ref = killable
    out = d / "killed"
    rng = random.Random(1234)
    cmd = _stiffopt_cmd() + ["study", str(d / "kill.yaml"), "--out", str(out), "--workers", "2",
                             "--no-progress"]
    kills = []
    for attempt in range(8):
        if len(kills) >= 3:
            break
        done = len(_rows(out)) if (out / STORE_NAME).exists() else 0
        if done >= 30:
            break
        # strike at a random moment: after a random number of further results (0 = while starting)
        strike_at = done + rng.choice([0, rng.randint(1, 6)])
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and p.poll() is None:
            n = len(_rows(out)) if (out / STORE_NAME).exists() else -1
            if n >= strike_at:
                break
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.3))
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
            kills.append(len(_rows(out)) if (out / STORE_NAME).exists() else None)
        p.wait()
        # the pool workers die with their parent (PR_SET_PDEATHSIG): the session empties by itself
        gone = False
        for _ in range(100):
            try:
                os.killpg(p.pid, 0)
            except ProcessLookupError:
                gone = True
                break
            time.sleep(0.05)
        if not gone:
            os.killpg(p.pid, signal.SIGKILL)
        assert gone, "pool workers outlived their SIGKILLed parent"
        if (out / STORE_NAME).exists():  # whatever was committed is intact and consistent
            rows = _rows(out)
            assert len({r[0] for r in rows}) == len(rows)
            for r in rows:
                assert r in ref, f"target {r[0]}: stored row differs from the uninterrupted run"
    assert len(kills) >= 3, kills
    before = len(_rows(out))
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    import re

    m = re.search(r"(\d+) targets computed, (\d+) resumed", " ".join(r.stdout.split()))
    assert m and int(m.group(2)) == before and int(m.group(1)) == 36 - before  # nothing recomputed
    final = _rows(out)
    assert [x[0] for x in final] == list(range(36))  # nothing lost, no duplicates
    assert final == ref  # the same values as an uninterrupted run


def test_second_process_on_the_same_store_is_refused(tiny, tmp_path):
    d, study, ref = tiny
    out = tmp_path / "busy"
    with ResultsStore.open(out, config_json=study.config_json(), targets=study.targets().table(),
                           stiffopt_version=__import__("stiffopt").__version__):
        r = subprocess.run(_stiffopt_cmd() + ["study", str(d / "tiny.yaml"), "--out", str(out),
                                              "--no-progress"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("error: results store in")
    assert "in use by another stiffopt process" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_store_of_another_config_or_version_is_detected(tmp_path):
    s = _synth()
    out = tmp_path / "o"
    run_study(s, out, workers=1, evaluator=synthetic_evaluator, progress=False)
    other = study_from_dict({**SYNTH, "seed": 12})
    with pytest.raises(StoreError, match="another config"):
        run_study(other, out, workers=1, evaluator=synthetic_evaluator, progress=False)
    with pytest.raises(StoreError, match="written by stiffopt"):
        run_study(s, out, workers=1, evaluator=synthetic_evaluator, progress=False,
                  stiffopt_version="0.0.1")
    info = run_study(other, out, workers=1, evaluator=synthetic_evaluator, progress=False, new=True)
    assert info.computed == 96 and info.skipped == 0


def test_neighbour_seeding_reports_and_never_worsens(tmp_path):
    cfg = {**SYNTH, "neighbour_seeding": {"enabled": True, "radius": 0.15, "max_neighbours": 2}}
    s = study_from_dict(cfg)
    out = tmp_path / "seed"
    info = run_study(s, out, workers=1, evaluator=synthetic_evaluator, progress=False)
    plain = tmp_path / "plain"
    run_study(_synth(), plain, workers=1, evaluator=synthetic_evaluator, progress=False)
    a, b = load_results(out), load_results(plain)
    # the synthetic evaluator reaches <= 0.9 m; a seeded target improves to 0.95 x base
    assert info.seeding["processed"] > 0 and info.seeding["improved_targets"] > 0
    ok = b.reached
    assert np.all(a.best_metric[ok] <= b.best_metric[ok] + 1e-15)
    assert np.array_equal(a.reached, b.reached)
    assert len(a.seeding) == info.seeding["processed"]  # the primary metric only (default)
    assert {m for _, m, _, _ in a.seeding} == {"tolerance"}
    # the other metric is untouched
    assert np.array_equal(a.metrics["axial_compliance"].best, b.metrics["axial_compliance"].best,
                          equal_nan=True)
    # resuming does not redo the pass
    again = run_study(s, out, workers=1, evaluator=synthetic_evaluator, progress=False)
    assert again.seeding == info.seeding
    # metrics: all re-optimises every metric
    cfg_all = {**cfg, "neighbour_seeding": {**cfg["neighbour_seeding"], "metrics": "all"}}
    info_all = run_study(study_from_dict(cfg_all), tmp_path / "all", workers=1,
                         evaluator=synthetic_evaluator, progress=False)
    assert len(load_results(tmp_path / "all").seeding) == 2 * info_all.seeding["processed"]


def test_bad_worker_count(tmp_path):
    with pytest.raises(Exception, match="--workers must be >= 1"):
        run_study(_synth(), tmp_path, workers=0, evaluator=synthetic_evaluator, progress=False)


def test_seeded_ik_puts_each_seed_at_the_start_with_the_closest_tool_rotation():
    import stiffopt
    from stiffopt.geometry import pose, rotation_about_z
    from stiffopt.study.build import SeededIK

    robot = stiffopt.load_robot("iiwa14")
    q_seed = np.array([0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.4])
    T_seed = robot.fk(q_seed)
    # 8 candidate targets: the seed's pose rotated about its tool z by 8 angles
    angles = np.linspace(-np.pi, np.pi, 8, endpoint=False)
    T = np.stack([T_seed @ pose(rotation_about_z(a), np.zeros(3)) for a in angles])
    closest = int(np.argmin(np.abs(angles)))
    got = {}

    class Recorder:
        def solve(self, robot, T_targets, seeds):
            got["seeds"] = np.array(seeds)
            return np.array(seeds), np.ones(len(seeds), bool)

    seeds = np.zeros((8, 7))
    SeededIK(Recorder(), q_seed[None]).solve(robot, T, seeds)
    assert np.allclose(got["seeds"][closest], q_seed)
    assert np.allclose(np.delete(got["seeds"], closest, axis=0), 0)
    assert np.allclose(seeds, 0)  # the caller's array is not modified


def test_ctrl_c_exits_130_keeps_results_and_leaves_no_workers(killable):
    d, ref = killable
    out = d / "ctrl_c"
    p = subprocess.Popen(_stiffopt_cmd() + ["study", str(d / "kill.yaml"), "--out", str(out),
                                            "--workers", "2", "--no-progress"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and p.poll() is None:
        if (out / STORE_NAME).exists() and len(_rows(out)) >= 2:
            break
        time.sleep(0.01)
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground group
    _, err = p.communicate(timeout=60)
    if p.returncode == 0:
        pytest.skip("the study finished before the interrupt")
    assert p.returncode == 130, err
    assert "run the same command again to resume" in err
    rows = _rows(out)
    assert rows and all(r in ref for r in rows)
    # no worker of the interrupted run is left running: they die with their parent, which can
    # take a moment on a loaded machine (an exited, not yet reaped process is not running)
    deadline = time.monotonic() + 15
    while _running_in_group(p.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _running_in_group(p.pid) == []


def _running_in_group(pgid: int) -> list[int]:
    """PIDs of the processes of group ``pgid`` that are not zombies (from /proc; os.killpg(pgid, 0)
    also counts exited processes that are not reaped yet)."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(d))
    return out


def test_load_results_while_the_study_runs(tmp_path):
    seen = []
    counts = []

    def peek(results):
        seen.extend(results)
        counts.append(int(load_results(tmp_path).done.sum()))  # read-only, without the run lock

    run_study(_synth(), tmp_path, workers=1, evaluator=synthetic_evaluator, progress=False, chunk_size=8,
              on_results=peek)
    assert counts == list(range(8, 97, 8))
