"""The typed study records (stiffopt.study.record) and the one JSON converter (stiffopt.fileio):
round trips, validation with one-line errors, the null policy for non-finite numbers, and stores
written by the code before the records (main at edf7351) that still load and resume."""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from stiffopt.errors import InputError, StiffoptError, StoreError
from stiffopt.fileio import json_dumps, to_jsonable
from stiffopt.study import load_results, run_study, study_from_dict
from stiffopt.study.evaluate import synthetic_evaluator
from stiffopt.study.record import FirstPass, MetricOutcome, TargetResult
from stiffopt.study.store import STORE_NAME, ResultsStore, read_rows

DATA = Path(__file__).parent / "data" / "store_from_main"

#: a results row's data exactly as the code before the records wrote it (a literal: every optional
#: key of that layout, a clearance stored null for +inf, a seeded row's first_pass/improvements)
OLD_ROW = """{"target": 7, "reached": true, "reason": "", "best_metric": 0.25, "worst_metric": 0.86,
 "evaluated": 23,
 "metrics": {"tolerance": {"reached": true, "best": 0.25, "worst": 0.86, "q_best": [0.1, -0.2, 0.3],
                           "q_worst": [0.4, 0.5, -0.6], "evaluated": 10, "reason": "",
                           "margins": {"joint_limit": 0.1, "singularity": 0.05, "clearance": null},
                           "compliance_uncertainty": {"probability_within": 0.97,
                               "probability_within_with_compliance_uncertainty": 0.91,
                               "expected_tolerance": 0.4, "expected_tolerance_with_compliance_uncertainty": 0.5,
                               "samples": 256}},
             "axial_compliance": {"reached": true, "best": 0.57, "worst": 1.8, "q_best": [0.7, 0.8, 0.9],
                                  "q_worst": [0.0, 0.1, 0.2], "margins": {"joint_limit": 0.2},
                                  "evaluated": 13, "reason": "", "from_other_metric": true},
             "path_metric": {"reached": false, "best": null, "worst": null, "q_best": null, "q_worst": null,
                             "margins": null, "evaluated": null, "reason": "no continuous motion",
                             "path": {"q": [[0.1, 0.2, 0.3]], "naive": null, "continuous": false}}},
 "first_pass": {"tolerance": {"best": 0.27, "q_best": [0.2, -0.3, 0.4], "reached": true},
                "axial_compliance": {"best": 0.57, "q_best": [0.7, 0.8, 0.9], "reached": true}},
 "improved": true, "improvements": [["tolerance", 0.27, 0.25]]}"""


def test_old_row_reads_as_a_record():
    r = TargetResult.from_json(OLD_ROW)
    assert r == TargetResult.from_json(json.loads(OLD_ROW))
    assert (r.target, r.reached, r.best_metric, r.worst_metric, r.evaluated) == (7, True, 0.25, 0.86, 23)
    t = r.metrics["tolerance"]
    assert t.q_best == (0.1, -0.2, 0.3) and t.margins["clearance"] is None
    assert t.compliance_uncertainty["samples"] == 256 and isinstance(t.compliance_uncertainty["samples"], int)
    assert r.metrics["axial_compliance"].from_other_metric
    p = r.metrics["path_metric"]
    assert p.evaluated == 0 and p.path["continuous"] is False and p.reason == "no continuous motion"
    assert r.first_pass["tolerance"] == FirstPass(reached=True, best=0.27, q_best=(0.2, -0.3, 0.4))
    assert r.improved and r.improvements == (("tolerance", 0.27, 0.25),)
    assert list(r.metrics) == ["tolerance", "axial_compliance", "path_metric"]  # the primary stays first


def test_round_trip_keeps_the_old_layout():
    """to_json writes the layout the old code wrote (optional keys only where set), so the JSON
    of an old row read and written again is the same data (evaluated null read as 0)."""
    old = json.loads(OLD_ROW)
    again = TargetResult.from_json(old).to_json()
    old["metrics"]["path_metric"]["evaluated"] = 0
    assert again == old
    plain = TargetResult.of(0, "m", {"m": MetricOutcome.unreached("collision")}).to_json()
    assert plain == {"target": 0, "reached": False, "reason": "collision", "best_metric": None,
                     "worst_metric": None, "evaluated": 0,
                     "metrics": {"m": {"reached": False, "best": None, "worst": None, "q_best": None,
                                       "q_worst": None, "margins": None, "evaluated": 0,
                                       "reason": "collision"}}}


def test_of_takes_the_primary_metric():
    a = MetricOutcome(reached=True, best=1.0, worst=2.0, q_best=[0, 0], q_worst=[0, 0], evaluated=4)
    b = MetricOutcome(reached=True, best=5.0, worst=6.0, evaluated=3)
    r = TargetResult.of(2, "b", {"a": a, "b": b})
    assert (r.best_metric, r.worst_metric, r.evaluated, r.reason) == (5.0, 6.0, 7, "")
    u = TargetResult.of(2, "a", {"a": MetricOutcome.unreached()})
    assert not u.reached and u.reason == "unreachable"


def test_records_are_frozen():
    r = TargetResult.from_json(OLD_ROW)
    with pytest.raises(Exception, match="frozen"):
        r.reached = False  # type: ignore[misc]
    with pytest.raises(Exception, match="frozen"):
        r.metrics["tolerance"].best = 0.0  # type: ignore[misc]
    assert r.metrics["tolerance"].replace(best=0.1).best == 0.1 and r.metrics["tolerance"].best == 0.25


@pytest.mark.parametrize("edit, fragment", [
    (lambda d: d["metrics"]["tolerance"].update(best="0.3 m"), "metrics.tolerance.best"),
    (lambda d: d["metrics"]["tolerance"].update(q_best=[0.1, "x"]), "metrics.tolerance.q_best.1"),
    (lambda d: d.update(target=-1), "target"),
    (lambda d: d.update(metrics=[1, 2]), "metrics"),
    (lambda d: d["metrics"]["tolerance"].update(bset=0.3), "metrics.tolerance.bset: Extra inputs"),
    (lambda d: d.pop("target"), "target: Field required"),
    (lambda d: d.update(improvements=[["tolerance", 1.0]]), "improvements.0"),
])
def test_wrong_data_is_one_line_naming_the_field(edit, fragment):
    d = json.loads(OLD_ROW)
    edit(d)
    with pytest.raises(InputError) as ei:
        TargetResult.from_json(d)
    assert isinstance(ei.value, StiffoptError) and "\n" not in str(ei.value)
    assert fragment in str(ei.value)


# ---------------------------------------------------------------------- the one JSON converter
def test_converter_policy_non_finite_is_null():
    obj = {"a": np.float32(1.5), "b": float("inf"), "c": -np.inf, "d": np.nan, "e": np.arange(3),
           "f": (np.int64(2), np.bool_(True)), 3: [np.array([1.0, np.nan])], "g": None, "h": "inf"}
    got = to_jsonable(obj)
    assert got == {"a": 1.5, "b": None, "c": None, "d": None, "e": [0, 1, 2], "f": [2, True],
                   "3": [[1.0, None]], "g": None, "h": "inf"}
    assert type(got["f"][0]) is int and type(got["f"][1]) is bool and type(got["a"]) is float
    text = json_dumps(obj)
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert "NaN" not in text and "Infinity" not in text
    assert to_jsonable(TargetResult.from_json(OLD_ROW))["metrics"]["tolerance"]["margins"]["clearance"] is None


def test_every_old_converter_name_is_the_one_converter():
    from stiffopt.cli import _common
    from stiffopt.path import export

    assert _common.to_jsonable is to_jsonable and export.to_jsonable is to_jsonable
    assert _common.to_jsonable({"x": math.inf}) == {"x": None}


def test_record_json_has_no_infinity():
    m = MetricOutcome(reached=True, best=1.0, worst=math.inf, margins={"clearance": math.inf})
    d = m.to_json()
    assert d["worst"] is None and d["margins"] == {"clearance": None}
    assert MetricOutcome.from_json(d).worst is None


# ---------------------------------------------------------------------- stores written before the records
def _digest(*parts) -> str:
    """The store's row digest, written out here (not the store's code): SHA-256 of the reprs."""
    return hashlib.sha256("\x1f".join(repr(p) for p in parts).encode()).hexdigest()[:16]


def _targets(n=10):
    T = np.tile(np.eye(4), (n, 1, 1))
    z = np.zeros(n, np.int64)
    return {"T_base_target": T, "source": z, "position": np.arange(n), "orientation": z, "hole": z,
            "placement": np.arange(n)}


def test_a_row_in_the_old_layout_is_read_and_resumed(tmp_path):
    with ResultsStore.open(tmp_path, config_json='{"a":1}', targets=_targets(),
                           stiffopt_version="0.1.0", extra_meta={"metrics": ["tolerance", "axial_compliance"]}):
        pass
    con = sqlite3.connect(tmp_path / STORE_NAME)
    row = (7, 1, 0.25, 0.86, OLD_ROW, "2025-01-01T00:00:00+00:00")
    con.execute("INSERT INTO results VALUES (?, ?, ?, ?, ?, ?, ?)", (*row, _digest(*row)))
    con.commit()
    con.close()
    with ResultsStore.open(tmp_path, config_json='{"a":1}', targets=_targets(), stiffopt_version="0.1.0") as st:
        assert st.finished() == {7}
        assert st.result(7) == TargetResult.from_json(OLD_ROW)
        new = TargetResult.of(3, "tolerance", {"tolerance": MetricOutcome.unreached("collision")})
        assert st.write_results([new, TargetResult.from_json(OLD_ROW)]) == 1  # 7 is kept, not rewritten
    rows = read_rows(tmp_path)
    assert rows.results[7] == TargetResult.from_json(OLD_ROW) and rows.results[3] == new


def test_a_row_of_the_wrong_shape_is_a_damaged_store(tmp_path):
    with ResultsStore.open(tmp_path, config_json='{"a":1}', targets=_targets(), stiffopt_version="0.1.0"):
        pass
    d = json.loads(OLD_ROW)
    d["metrics"]["tolerance"]["q_best"] = "not a configuration"
    con = sqlite3.connect(tmp_path / STORE_NAME)
    row = (7, 1, 0.25, 0.86, json.dumps(d), "2025-01-01T00:00:00+00:00")
    con.execute("INSERT INTO results VALUES (?, ?, ?, ?, ?, ?, ?)", (*row, _digest(*row)))
    con.commit()
    con.close()
    with pytest.raises(StoreError, match=r"damaged results store .*target 7 is not a result.*q_best") as ei:
        read_rows(tmp_path)
    assert "\n" not in str(ei.value)


def _main_config():
    # the config of tests/data/store_from_main/make_store.py (the store main wrote)
    ns = {}
    src = (DATA / "make_store.py").read_text()
    exec(compile(src[src.index("CFG = {"):src.index("out = Path")], "make_store.py", "exec"), ns)
    return ns["CFG"]


def test_a_store_written_by_main_loads_and_resumes_to_the_fresh_result(tmp_path):
    """tests/data/store_from_main/results.sqlite: written by main's code (make_store.py), stopped in
    the neighbour-seeding pass (12 targets, 4 seeded). It loads, resumes (the seeding pass goes on
    from the stored first-pass results) and ends equal to a study run from scratch."""
    out = tmp_path / "old"
    out.mkdir()
    shutil.copy(DATA / STORE_NAME, out / STORE_NAME)
    part = load_results(out)
    assert part.done.all() and len(part.seeding) == 4 * 1  # 4 seeded targets, the primary metric
    assert part.reason[-1] == "no IK solution" and part.reached.sum() == 8
    study = study_from_dict(_main_config())
    info = run_study(study, out, workers=1, evaluator=synthetic_evaluator, progress=False)
    assert info.skipped == 12 and info.computed == 0
    fresh = tmp_path / "fresh"
    run_study(study, fresh, workers=1, evaluator=synthetic_evaluator, progress=False)
    a, b = load_results(out), load_results(fresh)
    assert a.seeding == b.seeding and a.reason == b.reason
    for name in a.metric_names:
        for k in ("reached", "best", "worst", "q_best", "q_worst", "evaluated"):
            np.testing.assert_array_equal(getattr(a.metrics[name], k), getattr(b.metrics[name], k), err_msg=k)
    assert a.margins == b.margins
    assert read_rows(out).results == read_rows(fresh).results
