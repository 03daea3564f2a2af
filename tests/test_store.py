"""The SQLite results store: creation, resume bookkeeping, locking, foreign/corrupt files."""

import json
import os
import sqlite3

import numpy as np
import pytest

from stiffopt.fileio import MANIFEST_NAME
from stiffopt.errors import StoreError
from stiffopt.study.store import SCHEMA_VERSION, STORE_NAME, ResultsStore, config_hash, read_meta


def _targets(n=4):
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n) * 0.1
    z = np.zeros(n, np.int64)
    return {"T_base_target": T, "source": z, "position": np.arange(n), "orientation": z, "hole": z,
            "placement": np.arange(n)}


def _open(d, cfg='{"a":1}', version="0.1.0", **kw):
    return ResultsStore.open(d, config_json=cfg, targets=_targets(), stiffopt_version=version, **kw)


def _res(t, v=1.0):
    return {"target": t, "reached": True, "best_metric": v, "worst_metric": 2 * v, "metrics": {}}


def test_create_reopen_and_metadata(tmp_path):
    with _open(tmp_path, extra_meta={"joint_names": ["a", "b"]}) as st:
        assert st.finished() == set()
        assert st.write_results([_res(0), _res(2, 3.0)]) == 2
    meta = read_meta(tmp_path)
    assert meta.schema_version == SCHEMA_VERSION
    assert meta.config_sha256 == config_hash('{"a":1}') == __import__("hashlib").sha256(b'{"a":1}').hexdigest()
    assert meta.stiffopt_version == "0.1.0" and meta.n_targets == 4
    assert meta.extra["joint_names"] == ["a", "b"]
    assert meta.started_at.endswith("+00:00")
    with _open(tmp_path) as st:
        assert st.finished() == {0, 2}
        assert st.result(2).best_metric == 3.0
    # WAL mode is persistent in the file
    con = sqlite3.connect(tmp_path / STORE_NAME)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    con.close()


def test_no_duplicates_first_result_kept(tmp_path):
    with _open(tmp_path) as st:
        st.write_results([_res(1, 1.0)])
        assert st.write_results([_res(1, 5.0), _res(3)]) == 1
        assert st.count() == 2
        assert st.result(1).best_metric == 1.0


def test_nan_and_inf_stored_as_null(tmp_path):
    with _open(tmp_path) as st:
        st.write_results([{"target": 0, "reached": False, "best_metric": float("nan"),
                           "worst_metric": float("inf"), "metrics": {"m": {"best": np.nan}}}])
        r = st.result(0)
    assert r.best_metric is None and r.worst_metric is None and r.metrics["m"].best is None
    con = sqlite3.connect(tmp_path / STORE_NAME)  # strict JSON in the file: null, never NaN or Infinity
    (data,) = con.execute("SELECT data FROM results").fetchone()
    con.close()
    d = json.loads(data, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert d["best_metric"] is None and d["worst_metric"] is None and d["metrics"]["m"]["best"] is None


def test_changed_config_refused_unless_new(tmp_path):
    with _open(tmp_path) as st:
        st.write_results([_res(0)])
    with pytest.raises(StoreError, match="another config.*--new") as ei:
        with _open(tmp_path, cfg='{"a":2}'):
            pass
    assert "\n" not in str(ei.value)
    with _open(tmp_path, cfg='{"a":2}', new=True) as st:
        assert st.finished() == set()
    assert read_meta(tmp_path).config_sha256 == config_hash('{"a":2}')


def test_other_stiffopt_version_detected(tmp_path):
    with _open(tmp_path):
        pass
    with pytest.raises(StoreError, match=r"written by stiffopt 0\.1\.0, this is stiffopt 9\.9"):
        with _open(tmp_path, version="9.9"):
            pass


def test_second_opener_refused(tmp_path):
    with _open(tmp_path):
        with pytest.raises(StoreError, match="in use by another stiffopt process"):
            with _open(tmp_path):
                pass
    with _open(tmp_path):  # lock released on close
        pass


@pytest.mark.parametrize("content,msg", [
    (b"garbage, definitely not a database" * 10, "not an SQLite file"),
    (b"", "not an SQLite file"),
])
def test_not_sqlite_refused_and_untouched(tmp_path, content, msg):
    p = tmp_path / STORE_NAME
    p.write_bytes(content)
    with pytest.raises(StoreError, match=msg):
        with _open(tmp_path):
            pass
    assert p.read_bytes() == content


def test_foreign_sqlite_refused(tmp_path):
    con = sqlite3.connect(tmp_path / STORE_NAME)
    con.execute("CREATE TABLE things (x)")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match="not a stiffopt study store"):
        with _open(tmp_path):
            pass
    con = sqlite3.connect(tmp_path / "other.sqlite")
    con.execute("CREATE TABLE meta (key, value)")
    con.execute("INSERT INTO meta VALUES ('app', 'something-else')")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match="app='something-else'"):
        read_meta(tmp_path / "other.sqlite")


def test_other_schema_version_refused(tmp_path):
    with _open(tmp_path):
        pass
    con = sqlite3.connect(tmp_path / STORE_NAME)
    con.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match="schema version 99"):
        with _open(tmp_path):
            pass


def test_truncated_store_is_an_error(tmp_path):
    with _open(tmp_path) as st:
        st.write_results([_res(0)])
    p = tmp_path / STORE_NAME
    data = p.read_bytes()
    p.write_bytes(data[:100] + b"\xff" * 50)
    with pytest.raises(StoreError):
        with _open(tmp_path):
            pass


def test_creation_is_atomic(tmp_path, monkeypatch):
    """A failure while creating the store leaves no store (and no temporary file) behind."""
    import stiffopt.study.store as store_mod

    real = store_mod._connect

    class Boom(RuntimeError):
        pass

    def failing(path):
        con = real(path)

        class Wrapper:
            def __getattr__(self, k):
                return getattr(con, k)

            def executemany(self, sql, rows):
                if "INSERT INTO targets" in sql:
                    raise Boom("disk full")
                return con.executemany(sql, rows)

        return Wrapper()

    monkeypatch.setattr(store_mod, "_connect", failing)
    with pytest.raises(Boom):
        with _open(tmp_path):
            pass
    assert sorted(os.listdir(tmp_path)) == [MANIFEST_NAME, STORE_NAME + ".lock"]


def test_out_is_a_file(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(StoreError, match="not a folder"):
        with _open(f):
            pass


def test_targets_table_round_trip(tmp_path):
    with _open(tmp_path):
        pass
    con = sqlite3.connect(tmp_path / STORE_NAME)
    rows = con.execute("SELECT target, pose FROM targets ORDER BY target").fetchall()
    con.close()
    assert [r[0] for r in rows] == [0, 1, 2, 3]
    assert np.allclose(np.array(json.loads(rows[3][1])).reshape(4, 4), _targets()["T_base_target"][3])


def test_leftover_temporary_files_of_a_killed_creation_are_removed(tmp_path):
    stale = tmp_path / f".{STORE_NAME}.12345.tmp"
    stale.write_bytes(b"half")
    (tmp_path / f".{STORE_NAME}.12345.tmp-journal").write_bytes(b"x")
    with _open(tmp_path):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == [MANIFEST_NAME, STORE_NAME, STORE_NAME + ".lock"]


def test_unwritable_results_folder_is_a_store_error(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):  # running as root: permissions are not enforced
            pytest.skip("permissions not enforced for this user")
        with pytest.raises(StoreError, match="cannot write in the results folder"):
            with _open(ro):
                pass
    finally:
        ro.chmod(0o700)
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(StoreError):
        with _open(f / "sub"):
            pass


# ------------------------------------------------------------------------------ issue 15: trust
import contextlib  # noqa: E402
import random  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from stiffopt.errors import OutputError, StiffoptError  # noqa: E402
from stiffopt.study.store import DAMAGED_NAME, check_store, read_rows  # noqa: E402

SYNTH = {
    "name": "trust",
    "seed": 5,
    "process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                "wrench": {"type": "fixed", "force": [0, 0, -50]}},
    "metrics": ["tolerance", "axial_compliance"],
    "targets": [{"type": "workpiece", "holes": {"count": 3, "spacing": 0.01},
                 "positions": {"x": {"start": 0.3, "stop": 1.0, "step": 0.1}, "y": [0.0, 0.3]},
                 "orientations": [{"name": "h", "xyz": [0, 0, 0.1]}]}],
}


def _run(out, study=None, **kw):
    from stiffopt.study import run_study, study_from_dict
    from stiffopt.study.evaluate import synthetic_evaluator

    return run_study(study or study_from_dict(SYNTH), out, workers=1, evaluator=synthetic_evaluator,
                     progress=False, **kw)


def _rows(out):
    con = sqlite3.connect(Path(out) / STORE_NAME)
    rows = con.execute("SELECT target, reached, best_metric, worst_metric, data FROM results "
                       "ORDER BY target").fetchall()
    con.close()
    return rows


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "out"
    _run(out)
    return out, _rows(out)


def _one_line(exc) -> str:
    msg = str(exc)
    assert "\n" not in msg and isinstance(exc, StiffoptError), msg
    return msg


# -- content-addressed inputs -------------------------------------------------------------------
TRUST_STUDY = """\
name: inputs
seed: 2
robot: {urdf: robot.urdf, joint_compliance: compliance.yaml, tool: {xyz: [0, 0, 0.2]}}
process:
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
  wrench: {type: fixed, force: [0, 0, -50]}
metrics: [tolerance]
obstacles: [{type: mesh, name: fixture, file: fixture.stl, xyz: [0.9, 0.9, 0.0]}]
search: {starts: 4, refine: 1, refine_iters: 2, self_collision: false}
targets:
  - type: list
    poses: [{xyz: [0.55, 0.10, 0.25], z_axis: [0, 0, -1]}]
"""


@pytest.fixture
def input_study(tmp_path):
    import trimesh

    from stiffopt.robots import IIWA14_COMPLIANCE, IIWA14_URDF

    d = tmp_path / "study"
    d.mkdir()
    shutil.copy(IIWA14_URDF, d / "robot.urdf")
    shutil.copy(IIWA14_COMPLIANCE, d / "compliance.yaml")
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(d / "fixture.stl")
    (d / "s.yaml").write_text(TRUST_STUDY)
    return d


@pytest.mark.parametrize("name,edit", [
    ("compliance.yaml", lambda p: p.write_text(p.read_text().replace("80.0e-6", "81.0e-6"))),
    ("robot.urdf", lambda p: p.write_text(p.read_text() + "\n<!-- edited -->\n")),
    ("fixture.stl", lambda p: __import__("trimesh").creation.box(extents=(0.1, 0.1, 0.2)).export(p)),
])
def test_a_changed_input_file_refuses_resume_naming_the_file(input_study, name, edit):
    """Issue 15: editing the compliance file, the URDF or an obstacle mesh between runs must not
    resume silently ('0 targets computed, 40 resumed' with the old values)."""
    from stiffopt.study import load_study, run_study

    out = input_study / "out"
    info = run_study(load_study(input_study / "s.yaml"), out, workers=1, progress=False)
    assert info.computed == 1
    meta = read_meta(out)
    assert {"robot.urdf", "compliance.yaml", "fixture.stl"} <= set(meta.inputs)
    assert run_study(load_study(input_study / "s.yaml"), out, workers=1, progress=False).skipped == 1
    edit(input_study / name)
    with pytest.raises(StoreError) as ei:
        run_study(load_study(input_study / "s.yaml"), out, workers=1, progress=False)
    msg = _one_line(ei.value)
    assert f"input file '{name}' changed" in msg and "--new" in msg
    info = run_study(load_study(input_study / "s.yaml"), out, workers=1, progress=False, new=True)
    assert info.computed == 1 and read_meta(out).inputs[name] != meta.inputs[name]


def test_inputs_record_the_bundled_robot_and_plugins(tmp_path):
    from stiffopt.study import study_from_dict

    _run(tmp_path / "o")
    rec = read_meta(tmp_path / "o").inputs
    assert "<stiffopt>/robots/kuka_iiwa_14/iiwa14.urdf" in rec
    assert "<stiffopt>/robots/kuka_iiwa_14/compliance.yaml" in rec
    assert study_from_dict(SYNTH)  # the record does not depend on where the test runs


def test_changed_plugin_version_refuses_resume(tmp_path):
    with _open(tmp_path, inputs={"plugin stiffopt.metrics x": "pkg 1.0"}):
        pass
    with pytest.raises(StoreError, match=r"plugin stiffopt.metrics x changed \(pkg 1.0 -> pkg 1.1\)"):
        with _open(tmp_path, inputs={"plugin stiffopt.metrics x": "pkg 1.1"}):
            pass


# -- no writes through links -------------------------------------------------------------------
def test_symlinked_lock_file_is_refused_and_its_target_untouched(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(victim, out / (STORE_NAME + ".lock"))
    with pytest.raises(StoreError, match="symbolic link"):
        _run(out)
    assert victim.read_text() == "precious"


@pytest.mark.parametrize("suffix", ["", "-wal", "-shm"])
def test_symlinked_store_files_are_refused(tmp_path, suffix):
    victim = tmp_path / "victim.bin"
    victim.write_bytes(b"precious")
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(victim, str(out / STORE_NAME) + suffix)
    with pytest.raises(StiffoptError, match="symbolic link"):
        _run(out)
    assert victim.read_bytes() == b"precious"


def test_symlinked_report_and_csv_files_are_replaced_not_followed(tmp_path, reference):
    from stiffopt.study import write_csv, write_report

    out = tmp_path / "out"
    shutil.copytree(reference[0], out)
    write_csv(out)  # the names are stiffopt's (in its manifests): a link there is replaced
    write_report(out)
    victims = {}
    for rel in ("report/heatmap_tolerance.png", "report/index.html", "report/summary.json",
                "results.csv"):
        v = tmp_path / (rel.replace("/", "_") + ".victim")
        v.write_text("precious")
        with contextlib.suppress(FileNotFoundError):
            (out / rel).unlink()
        os.symlink(v, out / rel)
        victims[rel] = v
    write_csv(out)
    write_report(out)
    for rel, v in victims.items():
        assert v.read_text() == "precious", rel
        assert not (out / rel).is_symlink() and (out / rel).stat().st_size > 0, rel
    assert not [p for p in out.rglob(".*.tmp*")]  # no temporary file left


def test_symlinked_report_folder_is_refused(tmp_path, reference):
    from stiffopt.study import write_report

    out = tmp_path / "out"
    shutil.copytree(reference[0], out)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.rmtree(out / "report", ignore_errors=True)
    os.symlink(elsewhere, out / "report")
    with pytest.raises(OutputError, match="symbolic link") as ei:
        write_report(out)
    _one_line(ei.value)
    assert list(elsewhere.iterdir()) == []


# -- a lock that cannot be deleted away --------------------------------------------------------
def test_deleting_the_lock_file_does_not_let_a_second_writer_in(tmp_path):
    with _open(tmp_path) as st:
        st.write_results([_res(0)])
        os.unlink(tmp_path / (STORE_NAME + ".lock"))
        for new in (False, True):
            with pytest.raises(StoreError, match="in use by another stiffopt process"):
                with _open(tmp_path, new=new):
                    pass
        assert st.write_results([_res(1)]) == 1  # the first writer is unharmed
    with _open(tmp_path) as st:
        assert st.finished() == {0, 1}


def test_deleted_lock_file_under_a_running_study_cli(tmp_path):
    """The reproduced case: a study running, ``rm OUT/results.sqlite.lock``, then ``stiffopt study
    ... --out OUT --new --seed 9`` in another process: refused, and the first study's store kept."""
    cfg = tmp_path / "s.yaml"
    import yaml

    cfg.write_text(yaml.safe_dump(SYNTH))
    from stiffopt.study import study_from_dict

    study = study_from_dict(SYNTH)
    out = tmp_path / "out"
    with ResultsStore.open(out, config_json=study.config_json(), targets=study.targets().table(),
                           stiffopt_version=__import__("stiffopt").__version__) as st:
        st.write_results([_res(0)])
        os.unlink(out / (STORE_NAME + ".lock"))
        r = subprocess.run([sys.executable, "-c", "from stiffopt.cli import run; run()", "study", str(cfg),
                            "--out", str(out), "--new", "--seed", "9", "--no-progress", "--workers", "1"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        assert r.stderr.count("\n") == 1 and "in use by another stiffopt process" in r.stderr
        assert st.finished() == {0}
    assert read_meta(out).config_sha256 == config_hash(study.config_json())


# -- damage ---------------------------------------------------------------------------------------
def _damage(out: Path, how: str) -> None:
    con = sqlite3.connect(out / STORE_NAME)
    if how == "invalid-json":
        con.execute("UPDATE results SET data = '{not json' WHERE target = 3")
    elif how == "invalid-json-same-digest":  # a hand edit that also fixes nothing else
        con.execute("UPDATE results SET data = '[]' WHERE target = 3")
    elif how == "stray-target":
        con.execute("INSERT INTO results VALUES (99999, 1, 1.0, 1.0, '{}', 'x', 'y')")
    elif how == "dropped-table":
        con.execute("DROP TABLE results")
    elif how == "changed-number":
        con.execute("UPDATE results SET best_metric = best_metric * 1.5 WHERE target = 2")
    elif how == "dropped-target":
        con.execute("DELETE FROM targets WHERE target = 1")
    con.commit()
    con.close()


@pytest.mark.parametrize("how,fragment", [
    ("invalid-json", "target 3"),
    ("invalid-json-same-digest", "target 3"),
    ("stray-target", "target 99999, which does not exist"),
    ("dropped-table", "no such table: results"),
    ("changed-number", "target 2 does not match its digest"),
    ("dropped-target", "target rows"),
])
def test_damaged_store_is_one_line_in_study_export_and_view(tmp_path, reference, how, fragment, capsys):
    from stiffopt.cli import main
    from stiffopt.study import load_results

    out = tmp_path / "out"
    shutil.copytree(reference[0], out)
    _damage(out, how)
    for fn in (lambda: _run(out), lambda: load_results(out)):
        with pytest.raises(StoreError) as ei:
            fn()
        msg = _one_line(ei.value)
        assert fragment in msg and "damaged" in msg and "study-check" in msg, msg
    for argv in (["study-export", str(out)], ["view", str(out), "--no-browser"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("error: ") and fragment in err, err


def _flip(src: Path, dst: Path, seed: int) -> None:
    shutil.copytree(src, dst)
    p = dst / STORE_NAME
    data = bytearray(p.read_bytes())
    rng = random.Random(seed)
    start = rng.randrange(0, len(data) - 4096)
    for i in range(start, start + 4096):
        data[i] ^= 0xFF
    p.write_bytes(bytes(data))


@pytest.mark.parametrize("seed", range(12))
def test_byte_flipped_store_is_one_line_and_repairs_to_identical_results(tmp_path, reference, seed):
    """4 KiB of flipped bytes: resume is refused with one line (or, where SQLite never reads the
    damaged part, succeeds with identical results); study-check --repair salvages the intact rows
    and the resumed store equals the undamaged one."""
    ref_out, ref_rows = reference
    out = tmp_path / "out"
    _flip(ref_out, out, seed)
    try:
        _run(out)
    except StoreError as exc:
        _one_line(exc)
        try:
            report = check_store(out, repair=True)
        except StoreError as exc2:  # metadata or target list lost: only --new helps
            msg = _one_line(exc2)
            assert "--new" in msg
            _run(out, new=True)
        else:
            assert report.repaired or report.ok
            assert (out / DAMAGED_NAME).exists() == report.repaired
            assert all("\n" not in ln for ln in report.lines())
            info = _run(out)
            assert info.computed == len(report.lost_results) + len(report.lost_seeding) + (
                report.n_targets - report.results_intact - len(report.lost_results) - len(report.lost_seeding))
    assert _rows(out) == ref_rows
    assert check_store(out).ok


def test_study_check_cli_reports_and_repairs(tmp_path, reference, capsys):
    from stiffopt.cli import main

    out = tmp_path / "out"
    shutil.copytree(reference[0], out)
    assert main(["study-check", str(out)]) == 0
    assert "nothing lost" in capsys.readouterr().out
    _damage(out, "invalid-json")
    assert main(["study-check", str(out)]) == 2
    o, err = capsys.readouterr()
    assert "target 3" in o and err.count("\n") == 1 and "--repair" in err
    assert main(["study-check", str(out), "--repair"]) == 0
    o = capsys.readouterr().out
    assert "lost: 1 targets (3)" in o and "repaired" in o
    info = _run(out)
    assert info.computed == 1 and _rows(out) == reference[1]


def test_study_check_on_missing_or_foreign_store_is_one_line(tmp_path, capsys):
    from stiffopt.cli import main

    assert main(["study-check", str(tmp_path)]) == 2
    assert capsys.readouterr().err.count("\n") == 1


# -- full disks ------------------------------------------------------------------------------------
def test_simulated_disk_full_at_commit_is_one_line_and_resumes_identically(tmp_path, reference,
                                                                        monkeypatch):
    import stiffopt.study.store as store_mod

    real = store_mod._connect
    commits = {"n": 0}

    def full_after_three(path):
        con = real(path)

        class Wrapper:
            def __getattr__(self, k):
                return getattr(con, k)

            def execute(self, sql, *a):
                if sql == "COMMIT" and Path(path).name == STORE_NAME:
                    commits["n"] += 1
                    if commits["n"] > 3:
                        raise sqlite3.OperationalError("database or disk is full")
                return con.execute(sql, *a)

        return Wrapper()

    monkeypatch.setattr(store_mod, "_connect", full_after_three)
    out = tmp_path / "out"
    with pytest.raises(StoreError, match="No space left on device") as ei:
        _run(out, chunk_size=4)
    _one_line(ei.value)
    monkeypatch.setattr(store_mod, "_connect", real)
    kept = len(_rows(out))
    assert kept == 12  # three committed chunks of four: nothing committed is lost
    info = _run(out)
    assert info.skipped == kept and _rows(out) == reference[1]


def test_simulated_disk_full_while_writing_csv_and_report(tmp_path, reference, monkeypatch):
    import errno

    from stiffopt.study import write_csv, write_report

    out = tmp_path / "out"
    shutil.copytree(reference[0], out)
    before = (out / "results.csv").read_bytes() if (out / "results.csv").exists() else None
    real_replace = os.replace

    def enospc(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", enospc)
    for fn in (write_csv, write_report):
        with pytest.raises(OutputError, match="No space left on device") as ei:
            fn(out)
        _one_line(ei.value)
    monkeypatch.setattr(os, "replace", real_replace)
    after = (out / "results.csv").read_bytes() if (out / "results.csv").exists() else None
    assert after == before  # the old file is intact
    assert not [p for p in out.rglob(".*.tmp*")]


def _fill(path: Path, leave: int) -> None:
    """Fill the file system of ``path`` with a file, then give ``leave`` bytes back."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    try:
        with contextlib.suppress(OSError):
            while True:
                os.write(fd, b"\0" * 4096)
        os.ftruncate(fd, max(0, os.fstat(fd).st_size - leave))
    finally:
        os.close(fd)


@contextlib.contextmanager
def _tmpfs(path: Path, size: str):
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                       capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def test_small_tmpfs_as_out_gives_one_line_and_resumes_identically(tmp_path, reference, capsys):
    """A real full disk: --out on a 4 MiB tmpfs, most of it taken by a filler file."""
    import yaml

    from stiffopt.cli import main

    with _tmpfs(tmp_path / "small", "4m") as disk:
        filler = disk / "filler"
        out = disk / "out"
        _fill(filler, leave=24 * 1024)  # the store may be created, its results do not fit
        with pytest.raises(StiffoptError) as ei:
            for _ in range(3):  # creation may fit, the results not
                _run(out)
        msg = _one_line(ei.value)
        assert "No space left on device" in msg, msg
        filler.unlink()
        _run(out)
        assert _rows(out) == reference[1]
        # the CLI's exports on a full disk: one line, exit 2
        cfg = tmp_path / "s.yaml"
        cfg.write_text(yaml.safe_dump(SYNTH))
        _fill(filler, leave=0)
        code = main(["study-export", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1, err
        assert "No space left on device" in err or "a full disk" in err, err
        assert "damaged" not in err
        filler.unlink()
        assert main(["study-export", str(out)]) == 0


# -- paths -----------------------------------------------------------------------------------------
def test_out_path_with_hash_and_question_mark(tmp_path, reference):
    out = tmp_path / "run #1?x=%20"
    _run(out)
    assert _rows(out) == reference[1]
    assert read_rows(out).meta.n_targets == 48
    assert {p.name for p in out.iterdir()} <= {MANIFEST_NAME, STORE_NAME, STORE_NAME + ".lock", STORE_NAME + "-wal",
                                               STORE_NAME + "-shm"}
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no stray file beside it


XACRO_STUDY = """\
name: xacro
seed: 1
robot:
  urdf: ur_description/urdf/ur5.xacro
  package_dirs: [.]
  srdf: ur5.srdf
  joint_compliance: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]
  tool: {xyz: [0, 0, 0.1]}
process:
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
  wrench: {type: fixed, force: [0, 0, -50]}
metrics: [tolerance]
targets:
  - type: list
    poses: [{xyz: [0.4, 0.1, 0.3], z_axis: [0, 0, -1]}]
"""


@pytest.mark.parametrize("edit", ["urdf/inc/ur5_macro.xacro", "config/ur5/default_kinematics.yaml",
                                  "srdf"])
def test_a_changed_xacro_include_yaml_or_srdf_refuses_resume(tmp_path, edit):
    pytest.importorskip("xacro")
    from stiffopt.study import load_study

    src = Path(__file__).parent / "data" / "ur_description"
    shutil.copytree(src, tmp_path / "ur_description")
    (tmp_path / "ur5.srdf").write_text('<robot name="ur5"><disable_collisions link1="base_link" '
                                       'link2="shoulder_link" reason="Adjacent"/></robot>\n')
    (tmp_path / "s.yaml").write_text(XACRO_STUDY)
    out = tmp_path / "out"
    _run(out, load_study(tmp_path / "s.yaml"))
    rec = read_meta(out).inputs
    assert {"ur_description/urdf/ur5.xacro", "ur_description/urdf/inc/ur5_macro.xacro",
            "ur_description/config/ur5/default_kinematics.yaml", "ur5.srdf"} <= set(rec), sorted(rec)
    assert _run(out, load_study(tmp_path / "s.yaml")).skipped == 1
    p = tmp_path / "ur5.srdf" if edit == "srdf" else tmp_path / "ur_description" / edit
    p.write_text(p.read_text() + ("\n<!-- edited -->\n" if p.suffix != ".yaml" else "\n# edited\n"))
    with pytest.raises(StoreError) as ei:
        _run(out, load_study(tmp_path / "s.yaml"))
    assert f"input file '{p.relative_to(tmp_path).as_posix()}' changed" in _one_line(ei.value)
