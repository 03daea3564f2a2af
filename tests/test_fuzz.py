"""Issue 9: hypothesis fuzzing of configs and numeric inputs: no crash but the documented errors."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import array_shapes, arrays

import stiffopt
from stiffopt import gchisq, metrics
from stiffopt.process import tolerance as tolerances
from stiffopt.config import task_file_from_dict
from stiffopt.study.config import study_from_dict

# derandomize: CI explores the same examples every run (random exploration is for developers:
# run with --hypothesis-seed=N to look further)
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

BASE_TASK = {
    "robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}},
    "process": {"tolerance": {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3},
                "wrench": {"type": "fixed", "force": [0, 0, -50], "moment": [0, 0, 0]}},
    "metric": "tolerance",
    "task": {"xyz": [0.55, 0.10, 0.25], "axis": [0, 0, -1], "free_rotation": True},
    "search": {"seed": 0, "starts": 12},
}

BASE_STUDY = {
    "name": "fuzz", "seed": 1,
    "robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}},
    "process": {"tolerance": {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3},
                "wrench": {"type": "gaussian", "mean": [0, 0, -50, 0, 0, 0], "std": [0, 0, 5, 0, 0, 0]}},
    "metrics": ["tolerance"],
    "targets": [{"type": "list", "poses": [{"xyz": [0.55, 0.1, 0.25], "z_axis": [0, 0, -1]}]}],
}

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
)
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=7), st.dictionaries(st.text(max_size=6), inner, max_size=4)), max_leaves=12)


def _paths(d, prefix=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _mutate(base, data):
    d = copy.deepcopy(base)
    paths = list(_paths(d))
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        node = d
        for k in path[:-1]:
            node = node[k]
        if data.draw(st.booleans()):
            node[path[-1]] = data.draw(values)
        elif isinstance(node, dict):
            node.pop(path[-1], None)
            if data.draw(st.booleans()):
                node[data.draw(st.text(min_size=1, max_size=8))] = data.draw(values)
        paths = list(_paths(d))
        if not paths:
            break
    return d


@SETTINGS
@given(st.data())
def test_fuzzed_task_files_fail_only_with_documented_errors(data):
    d = _mutate(BASE_TASK, data)
    try:
        task_file_from_dict(d)
    except stiffopt.StiffoptError as exc:
        assert "\n" not in str(exc)


@SETTINGS
@given(st.data())
def test_fuzzed_study_files_fail_only_with_documented_errors(data):
    d = _mutate(BASE_STUDY, data)
    try:
        study_from_dict(d)
    except stiffopt.StiffoptError as exc:
        assert "\n" not in str(exc)


@SETTINGS
@given(st.text(max_size=200))
def test_fuzzed_yaml_text(text):
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        return
    try:
        task_file_from_dict(data)
    except stiffopt.StiffoptError as exc:
        assert "\n" not in str(exc)


floats_any = st.floats(allow_nan=True, allow_infinity=True, width=64)


@pytest.fixture(scope="module")
def robot():
    return stiffopt.load_robot("iiwa14")


@SETTINGS
@given(arrays(np.float64, array_shapes(min_dims=1, max_dims=3, max_side=8), elements=floats_any))
def test_fuzzed_configurations(robot, q):
    try:
        C = robot.compliance(q)
    except stiffopt.StiffoptError:
        return
    assert C.shape == q.shape[:-1] + (6, 6) and np.all(np.isfinite(C))


@SETTINGS
@given(arrays(np.float64, st.sampled_from([(6, 6), (5, 6), (6,), (2, 6, 6)]), elements=floats_any))
def test_fuzzed_tolerance_matrices(T):
    try:
        tol = tolerances.from_matrix(T)
    except stiffopt.StiffoptError:
        return
    assert np.all(np.linalg.eigvalsh(tol.matrix) >= -1e-9 * max(1.0, np.abs(tol.matrix).max()))


@SETTINGS
@given(arrays(np.float64, st.sampled_from([(6,), (3,), (2, 6)]),
              elements=st.one_of(st.floats(-1e6, 1e6), st.just(np.nan), st.just(np.inf))),
       st.floats(1e-6, 1e-3), st.floats(1e-4, 1e-2))
def test_fuzzed_wrenches_through_metric(F, eps, length):
    C = np.diag([1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4])
    try:
        m = metrics.tolerance(C, tolerances.cylinder(radius=eps, length=length), F)
    except stiffopt.StiffoptError:
        return
    assert np.all(m >= 0)


@SETTINGS
@given(st.lists(st.floats(-10, 10), min_size=1, max_size=5), st.one_of(st.floats(-5, 50), st.just(np.nan)),
       st.integers(-1, 3), st.floats(-1, 5))
def test_fuzzed_gchisq(weights, x, dof, nc):
    r = len(weights)
    try:
        p = gchisq.cdf(x, weights, [dof] * r, [nc] * r)
    except stiffopt.StiffoptError:
        return
    p = np.asarray(p)
    assert np.all((p >= -1e-9) & (p <= 1 + 1e-9))
