"""One schema per setting (issue 21, item 4): the file schemas and the examples are what they were,
the Python options are the file schemas, and the task, path and study files share one loader.

``tests/data/config_schemas.json`` holds the shapes of the task/path/study file schemas and the
validated examples as dumped on main (edcc29f) before the change; a deliberate change of a key, a
bound or a default regenerates it (``_shape`` below) and is listed in the change notes.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import yaml

from stiffopt import ConfigError, InputError
from stiffopt.cli import main
from stiffopt.config import SearchSpec, StrokeSpec, TaskFile, TaskFileSpec, load_task_file, task_file_from_dict
from stiffopt.configfile import ConfigFile, Spec
from stiffopt.optimise import SearchOptions, Stroke
from stiffopt.path.spec import PathFile, PathFileSpec, load_path_file, path_file_from_dict
from stiffopt.study.config import Study, StudySpec, load_study, study_from_dict

ROOT = Path(__file__).resolve().parents[1]
SNAPSHOT = json.loads((ROOT / "tests" / "data" / "config_schemas.json").read_text())
LOADERS = {"load_task_file": load_task_file, "load_path_file": load_path_file, "load_study": load_study}


def _shape(schema: dict) -> dict:
    """The schema with its ``$ref``s inlined and titles and descriptions left out: the keys, types,
    bounds and defaults a file is validated against, independent of class names and docstrings."""
    defs = schema.get("$defs", {})

    def walk(x):
        if isinstance(x, dict):
            if "$ref" in x:
                return walk(defs[x["$ref"].split("/")[-1]])
            return {k: walk(v) for k, v in x.items() if k not in ("description", "title", "$defs")}
        if isinstance(x, list):
            return [walk(v) for v in x]
        return x

    return walk(schema)


@pytest.mark.parametrize("spec", [TaskFileSpec, PathFileSpec, StudySpec], ids=lambda s: s.__name__)
def test_file_schema_is_unchanged(spec):
    assert _shape(spec.model_json_schema()) == SNAPSHOT["schemas"][spec.__name__]


@pytest.mark.parametrize("name", sorted(SNAPSHOT["examples"]))
def test_examples_load_identically(name):
    """Every example validates to the same settings; the study's store hash is the same (a stored
    study resumes)."""
    want = SNAPSHOT["examples"][name]
    got = LOADERS[want["loader"]](ROOT / "examples" / name)
    assert got.spec.model_dump(mode="json") == want["dump"]
    if "config_sha256" in want:
        assert hashlib.sha256(got.config_json().encode()).hexdigest() == want["config_sha256"]


def test_the_python_options_are_the_file_schemas():
    """SearchOptions is SearchSpec whose IK solver may also be an object; the stroke schema is
    Stroke itself."""
    assert StrokeSpec is Stroke
    assert issubclass(SearchOptions, SearchSpec)
    assert set(SearchOptions.model_fields) == set(SearchSpec.model_fields)
    for name, f in SearchSpec.model_fields.items():  # the same bounds and defaults, not a copy
        if name != "ik":  # a name in a file; a name or an IKSolver object in Python
            assert repr(SearchOptions.model_fields[name]) == repr(f), name
    assert SearchSpec().ik == "numeric" and SearchSpec().build().ik == "numeric"
    opts = SearchSpec(starts=12, tool_mesh="tool.stl").build(base_dir="/cell", refine=3)
    assert type(opts) is SearchOptions and (opts.starts, opts.refine) == (12, 3)
    assert opts.tool_mesh == str(Path("/cell/tool.stl"))
    assert "ik" not in opts.model_dump()
    assert opts.replace(seed=5).seed == 5 and opts.seed == 0


@pytest.mark.parametrize("section,value,python,fragment", [
    ("search", {"starts": 0}, lambda: SearchOptions(starts=0), "starts"),
    ("search", {"fd_step": 0.6}, lambda: SearchOptions(fd_step=0.6), "fd_step"),
    ("search", {"seed": 2**32}, lambda: SearchOptions(seed=2**32), "seed"),
    ("search", {"limit_margin": -1}, lambda: SearchOptions(limit_margin=-1), "limit_margin"),
    ("search", {"tool_radius": 0}, lambda: SearchOptions(tool_radius=0), "tool_radius"),
    ("search", {"starts": True}, lambda: SearchOptions(starts=True), "starts"),
    ("stroke", {"depth": -1e-3}, lambda: Stroke(depth=-1e-3), "depth"),
    ("stroke", {"aggregate": "max"}, lambda: Stroke(aggregate="max"), "aggregate"),
    ("stroke", {"step": 0}, lambda: Stroke(step=0), "step"),
])
def test_one_bound_two_messages(section, value, python, fragment):
    """A bound is written once; a file gets a ConfigError with the file, the field path and the
    value, Python an InputError naming the field and the value (both one line)."""
    data = yaml.safe_load((ROOT / "examples" / "drill_hole.yaml").read_text())
    if section == "search":
        data["search"] = {**data.get("search", {}), **value}
        where = f"search.{fragment}"
    else:
        data["task"] = {**data["task"], "stroke": value}
        where = f"task.stroke.{fragment}"
    with pytest.raises(ConfigError) as file_err:
        task_file_from_dict(data, name="hole.yaml")
    msg = str(file_err.value)
    assert msg.startswith(f"hole.yaml: {where}") and "\n" not in msg, msg
    assert repr(next(iter(value.values()))) in msg, msg
    with pytest.raises(InputError) as py_err:
        python()
    msg = str(py_err.value)
    assert not isinstance(py_err.value, ConfigError) and fragment in msg and "\n" not in msg, msg
    assert repr(next(iter(value.values()))) in msg, msg


def test_zero_length_stroke_is_refused_when_the_file_is_read():
    data = yaml.safe_load((ROOT / "examples" / "drill_hole.yaml").read_text())
    data["task"] = {**data["task"], "stroke": {"depth": 0}}
    with pytest.raises(ConfigError, match=r"^hole.yaml: task.stroke: zero length .*give depth, approach or exit > 0$"):
        task_file_from_dict(data, name="hole.yaml")
    with pytest.raises(InputError, match=r"^stroke: zero length"):
        Stroke(depth=0)


def test_numpy_integers_are_integers():
    import numpy as np

    assert SearchOptions(seed=np.int64(7), starts=np.int32(9)).seed == 7
    with pytest.raises(InputError, match="seed"):
        SearchOptions(seed=7.0)


@pytest.mark.parametrize("cls,from_dict,what", [
    (TaskFile, task_file_from_dict, "task file"),
    (PathFile, path_file_from_dict, "path file"),
    (Study, study_from_dict, "study config"),
])
def test_one_loader_for_the_three_files(tmp_path, cls, from_dict, what):
    assert issubclass(cls, ConfigFile) and issubclass(cls.schema, Spec)
    with pytest.raises(ConfigError, match=rf"^x.yaml: a {what} must be a mapping of keys, got list$"):
        from_dict([1, 2], name="x.yaml")
    f = tmp_path / "bad.yaml"
    f.write_text("robot: {nmae: iiwa14}\n")
    with pytest.raises(ConfigError, match=r"^bad.yaml: robot.nmae: unknown key; did you mean 'name'"):
        cls.load(f)
    f.write_text("robot: [\n")
    with pytest.raises(InputError, match=r"^bad.yaml: malformed YAML at line 2"):
        cls.load(f)


@pytest.mark.parametrize("example,args", [
    ("drill_hole.yaml", ["optimise"]),
    ("drill_pattern.yaml", ["path"]),
    ("drilling.yaml", ["study"]),
])
def test_cli_one_line_and_exit_2(tmp_path, capsys, example, args):
    data = yaml.safe_load((ROOT / "examples" / example).read_text())
    data["search"] = {**(data.get("search") or {}), "refine": 0}
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(data))
    extra = ["--out", str(tmp_path / "out")] if args[0] in ("study", "path") else []
    code = main([*args, str(f), *extra])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith("error: bad.yaml: search.refine: ") and "(got 0)" in err, err
    assert not (tmp_path / "out").exists()
