"""Issue 25, items 3-5: folders stiffopt does not own, workers and schedulers that do not answer,
names with control characters, booleans for integers, non-finite identification inputs, the
viewer on a public address.

CLI cases exit 2 with exactly one ``error: ...`` line on stderr and no traceback
(``test_bad_input_catalogue.test_cli_bad_input``).
"""

from __future__ import annotations

import http.server
import multiprocessing as mp
import os
import signal
import socket
import sqlite3
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import stiffopt
from stiffopt.cli import main
from stiffopt.errors import OutputError, StiffoptError, StoreError, WorkerTimeoutError
from stiffopt.fileio import MANIFEST_NAME, claim, foreign_files, may_write, write_text
from stiffopt.study import run_study, study_from_dict
from stiffopt.study.evaluate import synthetic_evaluator

import test_bad_input_catalogue as _cat
from test_bad_input_catalogue import GOOD_STUDY, _write

SYNTH = {
    "name": "synthetic",
    "seed": 11,
    "process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                "wrench": {"type": "fixed", "force": [0, 0, -50]}},
    "metrics": ["tolerance"],
    "targets": [{"type": "grid", "x": {"start": 0.3, "stop": 0.8, "step": 0.05}, "y": [0.0, 0.1], "z": 0.2}],
}


def _one_error_line(capsys, argv) -> str:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 2, (argv, out, err)
    assert "Traceback" not in err + out
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def _study(tmp_path: Path) -> Path:
    return _write(tmp_path, "s.yaml", GOOD_STUDY)


# ============================================================================ 3. folders
def test_out_with_foreign_files_is_refused_listing_them(tmp_path, capsys):
    out = tmp_path / "o"
    (out / "report").mkdir(parents=True)
    (out / "results.csv").write_text("my own table\n")
    (out / "report" / "index.html").write_text("<p>my page</p>")
    line = _one_error_line(capsys, ["study", _study(tmp_path), "--out", out, "--workers", "1", "--no-progress"])
    assert "is not empty and holds no stiffopt study" in line and "'report'" in line and "'results.csv'" in line
    assert "--force" in line
    assert sorted(p.name for p in out.iterdir()) == ["report", "results.csv"]  # nothing created
    assert (out / "results.csv").read_text() == "my own table\n"


def test_force_writes_beside_foreign_files_never_over_them(tmp_path, capsys):
    out = tmp_path / "o"
    (out / "report").mkdir(parents=True)
    (out / "results.csv").write_text("my own table\n")
    (out / "notes.txt").write_text("mine")
    (out / "report" / "index.html").write_text("<p>my page</p>")
    argv = ["study", _study(tmp_path), "--out", out, "--workers", "1", "--no-progress", "--force"]
    line = _one_error_line(capsys, argv)
    assert "results.csv" in line and "not written by stiffopt" in line
    assert not (out / "results.sqlite").exists()  # refused before any work
    (out / "results.csv").unlink()
    line = _one_error_line(capsys, argv)
    assert "report/index.html" in line and "not written by stiffopt" in line
    (out / "report" / "index.html").unlink()
    assert main([str(a) for a in argv]) == 0
    capsys.readouterr()
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "results.csv").stat().st_size > 0 and (out / "report" / "index.html").stat().st_size > 0
    # now the folder holds a stiffopt store: resuming and re-exporting need no --force
    assert main([str(a) for a in argv[:-1]]) == 0
    assert main(["study-export", str(out)]) == 0
    capsys.readouterr()
    assert (out / "notes.txt").read_text() == "mine"


def test_new_refuses_a_foreign_sqlite_file_and_keeps_it(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    con = sqlite3.connect(out / "results.sqlite")
    con.execute("CREATE TABLE invoices (id INTEGER, amount REAL)")
    con.execute("INSERT INTO invoices VALUES (1, 99.5)")
    con.commit()
    con.close()
    before = (out / "results.sqlite").read_bytes()
    line = _one_error_line(capsys, ["study", _study(tmp_path), "--out", out, "--new", "--workers", "1",
                                    "--no-progress"])
    assert "--new" in line and "not a stiffopt results store" in line and "never deletes" in line
    assert (out / "results.sqlite").read_bytes() == before
    # nor with --force
    _one_error_line(capsys, ["study", _study(tmp_path), "--out", out, "--new", "--force", "--workers", "1",
                             "--no-progress"])
    assert (out / "results.sqlite").read_bytes() == before


def test_new_replaces_stiffopt_s_own_store_even_when_damaged(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["study", _study(tmp_path), "--out", out, "--workers", "1", "--no-progress"]
    assert main([str(a) for a in argv]) == 0
    (out / "results.sqlite").write_bytes(b"garbage, not even SQLite" * 100)  # listed in the manifest
    assert main([str(a) for a in argv + ["--new"]]) == 0
    capsys.readouterr()
    assert main(["study-check", str(out)]) == 0


def test_a_store_written_before_manifests_is_still_replaced_by_new(tmp_path):
    s = study_from_dict(SYNTH)
    out = tmp_path / "o"
    run_study(s, out, workers=1, evaluator=synthetic_evaluator, progress=False)
    (out / MANIFEST_NAME).unlink()  # as an older stiffopt left it
    run_study(s, out, workers=1, evaluator=synthetic_evaluator, progress=False, new=True)


def test_a_folder_written_before_manifests_exports_and_resumes(tmp_path, capsys):
    s = study_from_dict(SYNTH)
    out = tmp_path / "o"
    run_study(s, out, workers=1, evaluator=synthetic_evaluator, progress=False)
    assert main(["study-export", str(out)]) == 0
    for m in (out / MANIFEST_NAME, out / "report" / MANIFEST_NAME):
        m.unlink()  # as an older stiffopt left the folder
    (out / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert main(["study-export", str(out)]) == 0
    run_study(s, out, workers=1, evaluator=synthetic_evaluator, progress=False)
    # (folders are not listed in manifests: stiffopt writes beside foreign files in them)
    assert foreign_files(out) == ["notes.txt", "report"] and foreign_files(out / "report") == []


@pytest.mark.parametrize("make", ["csv-link", "report-file-link"])
def test_a_link_stiffopt_did_not_make_is_not_replaced(tmp_path, make):
    out = tmp_path / "o"
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out.mkdir()
    (out / "mine.txt").write_text("x")
    target = out / "results.csv" if make == "csv-link" else out / "report" / "index.html"
    target.parent.mkdir(exist_ok=True)
    os.symlink(victim, target)
    with pytest.raises(OutputError, match="symbolic link and was not written by stiffopt"):
        run_study(study_from_dict(SYNTH), out, workers=1, evaluator=synthetic_evaluator, progress=False,
                  force=True)
    assert target.is_symlink() and victim.read_text() == "precious"


def _symlinked_folder(d: Path, name: str) -> Path:
    real = d / (name + ".real")
    real.mkdir()
    link = d / name
    os.symlink(real, link)
    return link


def _synthetic_log(d: Path) -> Path:
    from stiffopt.identify.synthetic_log import synthetic_log

    p = d / "log.csv"
    synthetic_log(seed=0).write_csv(p)
    return p


LINK_CASES = [
    ("study-out", lambda d: ["study", _study(d), "--out", _symlinked_folder(d, "o"), "--workers", "1",
                             "--no-progress"]),
    ("identify-plots", lambda d: ["identify", _synthetic_log(d), "--plots", _symlinked_folder(d, "plots")]),
    ("validate-plots", lambda d: ["validate", _write(d, "v.csv", "m,perf\n" + "".join(
        f"{i},{(i * 7) % 11}\n" for i in range(20))), "--performance", "perf", "--plots",
        _symlinked_folder(d, "vplots")]),
]


@pytest.mark.parametrize("argv_fn", [c[1] for c in LINK_CASES], ids=[c[0] for c in LINK_CASES])
def test_every_folder_option_refuses_a_symbolic_link(tmp_path, capsys, argv_fn):
    argv = [str(a) for a in argv_fn(tmp_path)]
    capsys.readouterr()
    _cat.test_cli_bad_input(tmp_path, capsys, lambda d: argv, "is a symbolic link")
    for real in tmp_path.glob("*.real"):
        assert list(real.iterdir()) == [], "nothing written through the link"


def test_report_and_path_export_folders_refuse_links(tmp_path):
    from stiffopt.path.export import check_outputs
    from stiffopt.study import write_report

    out = tmp_path / "o"
    run_study(study_from_dict(SYNTH), out, workers=1, evaluator=synthetic_evaluator, progress=False)
    with pytest.raises(OutputError, match="symbolic link"):
        write_report(out, _symlinked_folder(tmp_path, "rep"))
    with pytest.raises(OutputError, match="symbolic link"):
        check_outputs(_symlinked_folder(tmp_path, "path_out"))
    p = tmp_path / "path_out2"
    p.mkdir()
    (p / "trajectory.csv").write_text("my own")
    with pytest.raises(OutputError, match="trajectory.csv.*not written by stiffopt"):
        check_outputs(p)


def test_identify_plots_never_overwrite_a_foreign_figure(tmp_path, capsys):
    plots = tmp_path / "plots"
    plots.mkdir()
    (plots / "error_vs_torque.png").write_bytes(b"my own picture")
    (plots / "other.png").write_bytes(b"mine too")
    line = _one_error_line(capsys, ["identify", _synthetic_log(tmp_path), "--plots", plots])
    assert "error_vs_torque.png" in line and "not written by stiffopt" in line
    assert (plots / "error_vs_torque.png").read_bytes() == b"my own picture"
    (plots / "error_vs_torque.png").unlink()
    assert main(["identify", str(_synthetic_log(tmp_path)), "--plots", str(plots)]) == 0
    assert main(["identify", str(_synthetic_log(tmp_path)), "--plots", str(plots)]) == 0  # ours now
    capsys.readouterr()
    assert (plots / "other.png").read_bytes() == b"mine too"


def test_may_write_is_the_one_question(tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    assert may_write(d / "new.txt")
    (d / "theirs.txt").write_text("x")
    assert not may_write(d / "theirs.txt") and not may_write(d / MANIFEST_NAME)
    write_text(d / "ours.txt", "1", owned=True)
    assert may_write(d / "ours.txt")
    write_text(d / "ours.txt", "2", owned=True)  # rewriting our own file
    with pytest.raises(OutputError, match="theirs.txt"):
        write_text(d / "theirs.txt", "2", owned=True)
    assert (d / "theirs.txt").read_text() == "x"
    assert foreign_files(d) == ["theirs.txt"]
    (d / MANIFEST_NAME).write_text("{not json")
    with pytest.raises(OutputError, match="not a stiffopt manifest"):
        claim(d / "ours.txt")


def test_parallel_writers_share_the_manifest(tmp_path):
    """Forked writers (as the report's figure renderers) claim names under a folder lock: none
    is lost from the manifest."""
    d = tmp_path / "d"
    d.mkdir()
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_write_many, args=(d, k)) for k in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    assert foreign_files(d) == []
    assert all(may_write(d / f"f{k}_{i}.txt") for k in range(4) for i in range(25))


def _write_many(d: Path, k: int) -> None:
    for i in range(25):
        write_text(d / f"f{k}_{i}.txt", "x", owned=True)


# ============================================================================ 4. workers, schedulers
@pytest.fixture()
def http_port():
    """A real HTTP server on the loopback interface (a mistyped scheduler port)."""
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *a):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    try:
        yield srv.server_address[1]
    finally:
        srv.shutdown()
        srv.server_close()


def _closed_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _scheduler_case(tmp_path, capsys, address: str, *extra: str) -> tuple[str, float, str]:
    pytest.importorskip("distributed")
    out = tmp_path / "o"
    t0 = time.monotonic()
    code = main(["study", str(_study(tmp_path)), "--out", str(out), "--scheduler", address, *extra])
    dt = time.monotonic() - t0
    o, err = capsys.readouterr()
    assert code == 2, (o, err)
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err  # no progress bar before it
    assert not out.exists(), "refused before the store"
    return lines[0], dt, err


def test_scheduler_address_that_is_an_http_server_fails_within_seconds(tmp_path, capsys, http_port):
    addr = f"tcp://127.0.0.1:{http_port}"
    line, dt, _ = _scheduler_case(tmp_path, capsys, addr, "--connect-timeout", "2")
    assert repr(addr) in line and "not a Dask scheduler" in line and "2 s" in line
    assert dt < 60  # (hung for 40 minutes and more)


def test_closed_port_and_malformed_addresses_fail_quickly(tmp_path, capsys):
    port = _closed_port()
    line, dt, _ = _scheduler_case(tmp_path, capsys, f"tcp://127.0.0.1:{port}")
    assert f"127.0.0.1:{port}" in line and "Connection refused" in line
    for bad, frag in [("tcp://127.0.0.1:99999", "out of range"), ("tcp://[::1:80", "IPv6"),
                      ("tcp://127.0.0.1", "not a Dask scheduler address")]:
        line, dt, _ = _scheduler_case(tmp_path, capsys, bad)
        assert repr(bad) in line and frag in line, line


@pytest.mark.parametrize("bad", ["-1", "nan", "inf"])
def test_timeouts_must_be_finite_and_non_negative(tmp_path, capsys, bad):
    _cat.test_cli_bad_input(tmp_path, capsys, lambda d: ["study", str(_study(d)), "--out", str(d / "o"),
                                                    "--worker-timeout", bad], "--worker-timeout")


def _slow_evaluator(config, base_dir):
    ev = synthetic_evaluator(config, base_dir)

    def evaluate(job):
        time.sleep(0.15)
        return ev(job)

    return evaluate


def test_sigstopped_pool_workers_end_the_run_within_the_deadline_and_it_resumes(tmp_path):
    s = study_from_dict(SYNTH)
    n = 22
    out = tmp_path / "o"
    stopped: list[int] = []

    def stop_workers(results):
        if not stopped:
            kids = [p.pid for p in mp.active_children()]
            for pid in kids:
                os.kill(pid, signal.SIGSTOP)
            stopped.extend(kids)

    t0 = time.monotonic()
    try:
        with pytest.raises(WorkerTimeoutError) as ei:
            run_study(s, out, workers=2, evaluator=_slow_evaluator, progress=False, chunk_size=1,
                      on_results=stop_workers, worker_timeout=2.0, force_workers=True)
    finally:
        for pid in stopped:  # should they have survived, never leave stopped processes behind
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    dt = time.monotonic() - t0
    msg = str(ei.value)
    assert isinstance(ei.value, StiffoptError) and "\n" not in msg
    assert "within 2 s" in msg and "stopped (SIGSTOP)" in msg and "run the same command again" in msg
    assert any(f"pid {pid}" in msg for pid in stopped), (msg, stopped)
    assert dt < 60
    for pid in stopped:  # the stopped workers were killed and reaped
        assert not Path(f"/proc/{pid}").exists() or _state(pid) in ("Z", "X", None), (pid, msg, stopped, Path(f"/proc/{pid}/cmdline").read_bytes(), os.getpid(), Path(f"/proc/{pid}/stat").read_text())
    con = sqlite3.connect(out / "results.sqlite")
    kept = con.execute("SELECT COUNT(*) FROM results").fetchone()[0]
    con.close()
    assert 1 <= kept < n
    info = run_study(s, out, workers=2, evaluator=_slow_evaluator, progress=False, chunk_size=1,
                     force_workers=True)
    assert info.skipped == kept and info.computed == n - kept


def _state(pid: int):
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]
    except OSError:
        return None


def test_worker_timeout_zero_means_no_deadline():
    from stiffopt.study.runner import WORKER_TIMEOUT, _timeout

    assert _timeout(None, WORKER_TIMEOUT, "x") == WORKER_TIMEOUT and _timeout(0, 5.0, "x") is None
    with pytest.raises(stiffopt.InputError):
        _timeout(True, 5.0, "--worker-timeout")


# ============================================================================ 5. names, types, numbers
def _study_with(d: Path, old: str, new: str, name: str = "n.yaml") -> Path:
    assert old in GOOD_STUDY
    return _write(d, name, GOOD_STUDY.replace(old, new, 1))


NAME_CASES = [
    ("study-name-rlo", "name: catalogue", 'name: "evil\\u202Ename"', "U+202E (RIGHT-TO-LEFT OVERRIDE)"),
    ("study-name-nul", "name: catalogue", 'name: "evil\\0name"', "U+0000"),
    ("study-name-escape", "name: catalogue", 'name: "a\\e[2Jb"', "U+001B"),
    ("study-name-isolate", "name: catalogue", 'name: "a\\u2067b"', "U+2067"),
    ("study-name-zero-width", "name: catalogue", 'name: "a\\u200Bb"', "U+200B"),
    ("study-name-newline", "name: catalogue", 'name: "two\\nlines"', "U+000A"),
    ("target-name", "- {xyz: [0.55, 0.10, 0.25]", '- {name: "hole\\u202E1", xyz: [0.55, 0.10, 0.25]', "targets[0].poses[0].name"),
]


@pytest.mark.parametrize("old,new,fragment", [c[1:] for c in NAME_CASES], ids=[c[0] for c in NAME_CASES])
def test_names_with_control_or_bidi_characters_are_refused(tmp_path, capsys, old, new, fragment):
    cfg = _study_with(tmp_path, old, new)
    line = _one_error_line(capsys, ["study", cfg, "--out", tmp_path / "o", "--workers", "1", "--no-progress"])
    assert fragment in line
    assert line.isprintable(), repr(line)  # the character itself never reaches stderr
    assert not (tmp_path / "o").exists()


def test_obstacle_and_workpiece_names_are_checked_too():
    base = yaml.safe_load(GOOD_STUDY)
    with pytest.raises(stiffopt.ConfigError, match=r"obstacles\[0\]\.name.*U\+202E"):
        study_from_dict({**base, "obstacles": [{"type": "plane", "name": "floor\u202e"}]})
    wp = {"type": "workpiece", "name": "vice\x00", "holes": {"count": 1, "spacing": 0.01},
          "positions": {"x": [0.5], "y": [0.0]}, "orientations": [{"name": "h", "xyz": [0, 0, 0.1]}]}
    with pytest.raises(stiffopt.ConfigError, match=r"targets\[0\]\.workpiece\.name|targets\[0\]\.name"):
        study_from_dict({**base, "targets": [wp]})
    wp["name"], wp["orientations"][0]["name"] = "vice", "h\u202d"
    with pytest.raises(stiffopt.ConfigError, match="U\\+202D"):
        study_from_dict({**base, "targets": [wp]})
    # printable Unicode is fine
    s = study_from_dict({**base, "name": "Bohrbild Ø5 – Halter 中"})
    assert s.spec.name == "Bohrbild Ø5 – Halter 中"


def test_every_error_message_escapes_hidden_characters():
    e = stiffopt.InputError("unknown robot 'iiwa\u202e14\x00'")
    assert str(e) == "unknown robot 'iiwa\\u202e14\\x00'" and str(e).isprintable()


def test_csv_column_names_with_control_characters_are_refused(tmp_path, capsys):
    p = _write(tmp_path, "v.csv", "m\u202e,perf\n" + "".join(f"{i},{(i * 7) % 11}\n" for i in range(12)))
    line = _one_error_line(capsys, ["validate", p, "--performance", "perf"])
    assert "column 1 name" in line and "U+202E" in line


INT_CASES = [
    ("study-seed-true", "seed: 1", "seed: true", "seed: Input should be a valid integer (got True)"),
    ("starts-true", "starts: 8", "starts: true", "search.starts: Input should be a valid integer (got True)"),
    ("refine-false", "refine: 1", "refine: false", "search.refine"),
    ("refine-iters-float", "refine_iters: 5", "refine_iters: 5.5", "search.refine_iters"),
]


@pytest.mark.parametrize("old,new,fragment", [c[1:] for c in INT_CASES], ids=[c[0] for c in INT_CASES])
def test_booleans_are_refused_where_integers_are_expected(tmp_path, capsys, old, new, fragment):
    line = _one_error_line(capsys, ["study", _study_with(tmp_path, old, new), "--out", tmp_path / "o"])
    assert fragment in line


def test_booleans_for_integers_in_task_path_and_python_options():
    from stiffopt.config import task_file_from_dict
    from stiffopt.optimise import SearchOptions
    from test_bad_input_catalogue import GOOD_TASK

    t = yaml.safe_load(GOOD_TASK)
    with pytest.raises(stiffopt.ConfigError, match="search.seed"):
        task_file_from_dict({**t, "search": {"seed": True}})
    with pytest.raises(stiffopt.ConfigError, match=r"limits\.targets"):
        study_from_dict({**yaml.safe_load(GOOD_STUDY), "limits": {"targets": True}})
    with pytest.raises(stiffopt.InputError, match="starts"):
        SearchOptions(starts=True)
    wp = {"type": "mesh", "file": "x.stl", "count": True}
    with pytest.raises(stiffopt.ConfigError, match=r"count"):
        study_from_dict({**yaml.safe_load(GOOD_STUDY), "targets": [wp]})


def _tracker_csv(d: Path, col: str, value: str) -> Path:
    from stiffopt.identify.synthetic_tracker import synthetic_measurements

    p = d / "m.csv"
    synthetic_measurements(stiffopt.load_robot("iiwa14"), n=12, seed=0).write_csv(p)
    lines = p.read_text().splitlines()
    head = lines[0].split(",")
    row = lines[3].split(",")
    row[head.index(col)] = value
    lines[3] = ",".join(row)
    return _write(d, f"m_{col}.csv", "\n".join(lines) + "\n")


def _log_csv(d: Path, col: str, value: str) -> Path:
    from stiffopt.identify.synthetic_log import synthetic_log

    p = d / "log.csv"
    synthetic_log(seed=0).write_csv(p)
    lines = p.read_text().splitlines()
    head = lines[0].split(",")
    row = lines[300].split(",")
    row[head.index(col)] = value
    lines[300] = ",".join(row)
    return _write(d, f"log_{col}.csv", "\n".join(lines) + "\n")


def _design_csv(d: Path, value: str) -> Path:
    q = "0.1,0.5,0,-1,0,1,0"
    return _write(d, "design.csv", "q_1,q_2,q_3,q_4,q_5,q_6,q_7,fx,fy,fz,mx,my,mz\n"
                  + "".join(f"{q},0,0,{value if i == 2 else -50},0,0,0\n" for i in range(10)))


NUMBER_CASES = [
    # identify-cartesian: fz = 1e308 ended in an IndexError traceback in least_squares.py
    ("cartesian-fz-1e308", lambda d: ["identify-cartesian", _tracker_csv(d, "fz", "1e308")], "column 'fz' measurement 3 = 1e+308 N"),
    ("cartesian-fz-1e200", lambda d: ["identify-cartesian", _tracker_csv(d, "fz", "1e200")], "column 'fz'"),
    ("cartesian-dx-1e308", lambda d: ["identify-cartesian", _tracker_csv(d, "dx", "1e308")], "column 'dx'"),
    ("cartesian-q-1e308", lambda d: ["identify-cartesian", _tracker_csv(d, "q_2", "1e308")], "column 'q_2'"),
    ("cartesian-mz-inf", lambda d: ["identify-cartesian", _tracker_csv(d, "mz", "inf")], "column 'mz' row 3"),
    ("cartesian-sigma-d-1e308", lambda d: ["identify-cartesian", _tracker_csv(d, "fz", "-50"), "--sigma-d", "1e308"], "--sigma-d"),
    ("cartesian-sigma-d-tiny", lambda d: ["identify-cartesian", _tracker_csv(d, "fz", "-50"), "--sigma-d", "1e-300"], "--sigma-d"),
    ("cartesian-sigma-r-nan", lambda d: ["identify-cartesian", _tracker_csv(d, "fz", "-50"), "--sigma-r", "nan"], "--sigma-r"),
    ("identify-tau-1e308", lambda d: ["identify", _log_csv(d, "tau_ext_2", "1e308")], "column 'tau_ext_2' sample 300"),
    ("identify-q-1e308", lambda d: ["identify", _log_csv(d, "q_msr_3", "-1e308")], "column 'q_msr_3'"),
    ("identify-time-1e308", lambda d: ["identify", _log_csv(d, "time", "1e308")], "time"),
    ("identify-rest-time-nan", lambda d: ["identify", _log_csv(d, "time", "1.4995"), "--rest-time", "nan"], "--rest-time"),
    ("identify-fraction-inf", lambda d: ["identify", _log_csv(d, "time", "1.4995"), "--fraction", "inf"], "fraction"),
    ("design-force-1e308", lambda d: ["design-measurements", "--n", "6", "--candidates", "30", "--force", "1e308"], "force"),
    ("design-sigma-1e308", lambda d: ["design-measurements", "--n", "6", "--candidates", "30", "--sigma", "1e308"], "sigma"),
    ("design-moment-nan", lambda d: ["design-measurements", "--n", "6", "--candidates", "30", "--moment", "nan"], "moment"),
    ("design-file-fz-1e308", lambda d: ["synthetic-measurements", d / "sm.csv", "--design", _design_csv(d, "1e308")],
     "column 'fz' row 3"),
    ("validate-inf-cell", lambda d: ["validate", _write(d, "vi.csv", "m,perf\n" + "".join(
        f"{'inf' if i == 4 else i},{(i * 7) % 11}\n" for i in range(12))), "--performance", "perf"], "column 'm' row 5 is 'inf'"),
    ("validate-nan-cell", lambda d: ["validate", _write(d, "vn.csv", "m,perf\n" + "".join(
        f"{i},{'nan' if i == 2 else (i * 7) % 11}\n" for i in range(12))), "--performance", "perf"], "column 'perf' row 3"),
    ("validate-confidence-nan", lambda d: ["validate", _write(d, "vc.csv", "m,perf\n" + "".join(
        f"{i},{(i * 7) % 11}\n" for i in range(12))), "--performance", "perf", "--confidence", "nan"], "confidence"),
]


@pytest.mark.parametrize("argv_fn,fragment", [c[1:] for c in NUMBER_CASES], ids=[c[0] for c in NUMBER_CASES])
def test_non_finite_or_overflowing_identification_inputs(tmp_path, capsys, argv_fn, fragment):
    argv = [str(a) for a in argv_fn(tmp_path)]
    capsys.readouterr()
    _cat.test_cli_bad_input(tmp_path, capsys, lambda d: argv, fragment)


def test_identification_api_refuses_overflowing_arrays():
    from stiffopt.identify import LoadLog
    from stiffopt.identify.tracker_data import TrackerMeasurements

    q = np.zeros((3, 7))
    F = np.zeros((3, 6))
    F[1, 2] = 1e308
    with pytest.raises(stiffopt.InputError, match=r"'fz' measurement 2 = 1e\+308 N"):
        TrackerMeasurements.from_arrays(q, F, np.zeros((3, 3)), source="api")
    t = np.arange(20.0)
    tau = np.zeros((20, 7))
    tau[5, 0] = -1e300
    with pytest.raises(stiffopt.InputError, match="'tau_ext_1' sample 6"):
        LoadLog.from_arrays(t, np.zeros((20, 7)), np.zeros((20, 7)), tau, source="api")


@pytest.mark.parametrize("host,warned", [("0.0.0.0", True), ("127.0.0.1", False), ("localhost", False),
                                         ("::", True)])
def test_viewer_on_a_public_address_warns_that_it_has_no_authentication(capsys, host, warned):
    pytest.importorskip("viser")
    if host == "::" and not socket.has_ipv6:
        pytest.skip("no IPv6")
    try:
        code = main(["view", "--host", host, "--port", "0", "--no-browser", "--exit-after-start"])
    except OSError:  # pragma: no cover - an address family this machine lacks
        pytest.skip(f"cannot bind {host}")
    _, err = capsys.readouterr()
    if code != 0 and "not an address of this machine" in err:
        pytest.skip(f"cannot bind {host}")
    assert code == 0, err
    warn = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    if warned:
        assert len(warn) == 1 and "no authentication" in warn[0] and "anyone who can reach that port" in warn[0]
    else:
        assert not any("authentication" in ln for ln in warn), err


def test_is_loopback():
    from stiffopt.viewer._server import is_loopback

    assert is_loopback("127.0.0.1") and is_loopback("127.1.2.3") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("::") and not is_loopback("192.168.1.5")


# ---------------------------------------------------------------- the hostile review's findings
def test_identify_out_never_overwrites_a_foreign_file(tmp_path):
    """An existing file at identify's --out is replaced only when it is a compliance file: never
    the command's own input log, a URDF or any other file."""
    log = _synthetic_log(tmp_path)
    before = log.read_bytes()
    assert main(["identify", str(log), "--out", str(log)]) == 2
    assert log.read_bytes() == before
    other = tmp_path / "robot.urdf"
    other.write_text("<robot name='mine'/>")
    assert main(["identify", str(log), "--out", str(other)]) == 2
    assert other.read_text() == "<robot name='mine'/>"
    ok = tmp_path / "c.yaml"
    assert main(["identify", str(log), "--out", str(ok)]) == 0
    assert main(["identify", str(log), "--out", str(ok)]) == 0  # its own file: replaced


@pytest.mark.parametrize("args, field", [
    (["compliance", "--tool-xyz", "1e308 0 0"], "--tool-xyz"),
    (["compliance", "--wrench", "1e308 0 0 0 0 0"], "--wrench"),
    (["compliance", "--joint-compliance", "1e308 1e308 1e308 1e308 1e308 1e308 1e308"], "joint_compliance"),
    (["compliance", "--gravity", "--payload", "1e308 0 0 0"], "mass"),
])
def test_absurd_magnitudes_are_one_line_errors(capsys, args, field):
    from stiffopt.cli import main

    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and field in err[0], err


def test_urdf_with_inverted_limits_or_huge_origins_is_refused(tmp_path):
    import stiffopt
    from stiffopt import InputError

    def urdf(origin="0 0 0.1", lower="-1", upper="1"):
        return (f"<robot name='r'><link name='a'/><link name='b'/><joint name='j' type='revolute'>"
                f"<parent link='a'/><child link='b'/><origin xyz='{origin}'/><axis xyz='0 0 1'/>"
                f"<limit lower='{lower}' upper='{upper}' effort='1' velocity='1'/></joint></robot>")

    for text, what in ((urdf(origin="0 0 1e308"), "joint origin offsets"), (urdf(lower="3", upper="-3"), "lower limit")):
        p = tmp_path / "r.urdf"
        p.write_text(text)
        with pytest.raises(InputError, match=what):
            stiffopt.Robot.from_file(p, joint_compliance=[1e-4])
    p.write_text(urdf())
    assert stiffopt.Robot.from_file(p, joint_compliance=[1e-4]).n == 1


def test_xacro_load_yaml_beside_the_file_from_another_folder(tmp_path, monkeypatch):
    """A relative load_yaml starts from the xacro file's folder, whatever the working folder."""
    import stiffopt

    d = tmp_path / "x"
    d.mkdir()
    (d / "s.yaml").write_text("a: 0.3\n")
    (d / "y.xacro").write_text(
        "<?xml version='1.0'?><robot xmlns:xacro='http://www.ros.org/wiki/xacro' name='y'>"
        "<xacro:property name='p' value=\"${xacro.load_yaml('s.yaml')}\"/><link name='base'/><link name='l1'/>"
        "<joint name='j1' type='revolute'><parent link='base'/><child link='l1'/>"
        "<origin xyz=\"0 0 ${p['a']}\"/><axis xyz='0 0 1'/><limit lower='-1' upper='1' effort='1' velocity='1'/>"
        "</joint></robot>")
    monkeypatch.chdir(tmp_path)
    r = stiffopt.Robot.from_file("x/y.xacro", joint_compliance=[1e-4])
    np.testing.assert_allclose(r.fk(np.zeros(1))[:3, 3], [0, 0, 0.3], atol=1e-12)


def _hang(job):  # a worker that never finishes (as a SIGSTOPped one)
    time.sleep(120)


def test_recommendation_stage_pool_has_a_progress_deadline():
    """The recommendation stage's pool (misplacement test, refinement) ends in one line when no
    worker finishes within the deadline, as the targets' pool does; its workers are killed."""
    from stiffopt.study.runner import _Prepared, batch_backend

    t0 = time.monotonic()
    with pytest.raises(WorkerTimeoutError, match="no study worker finished"):
        with batch_backend(_Prepared(_hang, ["j"]), 2, None, worker_timeout=1.0, store_path="s") as run:
            run([object(), object()])
    assert time.monotonic() - t0 < 30
