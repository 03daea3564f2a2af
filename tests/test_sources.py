"""The extension points of issue 21: robot description formats, IK solvers and study target
sources as entry-point registries, loaded from a third-party distribution on sys.path (a real
``*.dist-info/entry_points.txt``, as pip would install it), and their conformance checks."""

from __future__ import annotations

import gzip
import sys
import textwrap
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

import stiffopt
from stiffopt import plugins
from stiffopt.description import format_for
from stiffopt.errors import InputError, StiffoptError, UnknownNameError
from stiffopt.optimise import IKSolver, NumericIK, SearchOptions, ik_solver
from stiffopt.plugins import PluginError, Registry
from stiffopt.robots import IIWA14_URDF
from stiffopt.testing import check_ik_solver, check_robot_format, check_robot_source, check_target_source

ROOT = Path(__file__).resolve().parents[1]
NEW = (plugins.ROBOT_FORMATS, plugins.IK_SOLVERS, plugins.TARGET_SOURCES)

DEMO = '''
"""A third-party stiffopt plugin package (test fixture)."""
import gzip
from pathlib import Path
from typing import Literal

import numpy as np

from stiffopt import limits
from stiffopt.description import check_sizes, prepare_urdf, read_description
from stiffopt.errors import LimitError
from stiffopt.geometry import pose_from_xyz_rpy
from stiffopt.optimise import IKSolver, NumericIK
from stiffopt.robots.urdf import URDF
from stiffopt.study.target_source import Placed, TargetSourceSpec


class GzipURDF(URDF):
    """URDF compressed with gzip (``robot.urdf.gz``)."""
    name = "urdf_gz"
    kind = "gzip URDF"
    name_endings = (".urdf.gz",)
    root_tags = ()

    def prepare(self, path, search, **kwargs):
        raw = read_description(path, "gzip URDF file", binary=True)
        cap = limits.get("description_mib") * 2**20
        text = gzip.GzipFile(fileobj=__import__("io").BytesIO(raw)).read(cap + 1)
        if len(text) > cap:
            raise LimitError(f"gzip URDF file {str(path)!r} expands to more than the limit")
        check_sizes(text, path, "URDF in gzip file", "urdf")
        return prepare_urdf(path, text.decode("utf-8", "replace"), search, self.name)


class PolishedIK(IKSolver):
    """Numeric IK with a second, finer pass (a stand-in for an analytic solver)."""

    def __init__(self, max_iter=40, margin=0.0):
        self.coarse = NumericIK(max_iter=max_iter, margin=margin, max_step=0.3)
        self.fine = NumericIK(max_iter=20, margin=margin, tol_pos=1e-10, tol_rot=1e-9)

    @classmethod
    def for_search(cls, *, max_iter, margin, stall=0):
        return cls(max_iter=max_iter, margin=margin)

    def solve(self, robot, T_targets, seeds):
        q, ok = self.coarse.solve(robot, T_targets, seeds)
        return self.fine.solve(robot, T_targets, q)


class RingTargets(TargetSourceSpec):
    """``count`` holes on a circle of ``radius`` (m) around ``centre`` (base frame), tool down."""
    type: Literal["ring"]
    count: int
    radius: float
    centre: tuple[float, float, float] = (0.55, 0.0, 0.2)

    def expand(self, base_dir):
        for k in range(self.count):
            a = 2 * np.pi * k / self.count
            xyz = np.asarray(self.centre) + self.radius * np.array([np.cos(a), np.sin(a), 0.0])
            T = pose_from_xyz_rpy(xyz, (np.pi, 0.0, 0.0))
            yield Placed(k, 0, f"hole {k}", T, xyz, T[None])


class NotAnIKSolver:
    def solve(self, robot, T, seeds):
        return seeds, np.ones(len(seeds), bool)


class NotASource(TargetSourceSpec):  # its type is not Literal["bad_targets"]
    type: str = "bad_targets"
'''

ENTRY_POINTS = """
[stiffopt.robot_formats]
urdf_gz = stiffopt_demo_plugins:GzipURDF

[stiffopt.ik_solvers]
polished = stiffopt_demo_plugins:PolishedIK
not_a_solver = stiffopt_demo_plugins:NotAnIKSolver
missing_module = stiffopt_no_such_module_xyz:Solver

[stiffopt.target_sources]
ring = stiffopt_demo_plugins:RingTargets
bad_targets = stiffopt_demo_plugins:NotASource
"""


def _install(root: Path, name: str, module: str, entry_points: str) -> None:
    (root / f"{name}.py").write_text(module)
    di = root / f"{name}-1.0.dist-info"
    di.mkdir()
    (di / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name.replace('_', '-')}\nVersion: 1.0\n")
    (di / "entry_points.txt").write_text(textwrap.dedent(entry_points))


@pytest.fixture
def demo(tmp_path, monkeypatch):
    """A third-party plugin distribution on sys.path; the registries rescan before and after."""
    _install(tmp_path, "stiffopt_demo_plugins", DEMO, ENTRY_POINTS)
    monkeypatch.syspath_prepend(str(tmp_path))
    for r in NEW:
        r.refresh()
    yield tmp_path
    monkeypatch.undo()
    sys.modules.pop("stiffopt_demo_plugins", None)
    for r in NEW:
        r.refresh()


@pytest.fixture(scope="module")
def iiwa():
    return stiffopt.load_robot("iiwa14", tool=np.eye(4))


# --- built-ins ---------------------------------------------------------------------------------
def test_the_builtins_of_the_new_groups_are_declared_in_pyproject():
    """After `pip install -e .` the metadata holds the same values the registries fall back on."""
    eps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]
    for r in NEW:
        assert eps[r.group] == r.builtins, r.group
        for value in r.builtins.values():  # every value loads
            assert Registry(r.group, r.kind, {"x": value}).get("x") is not None


def test_builtins_are_found_without_any_entry_point(monkeypatch):
    """An environment installed before the groups existed still finds the built-ins."""
    monkeypatch.setattr(plugins.metadata, "entry_points", lambda group=None, **kw: [])
    reg = Registry("stiffopt.ik_solvers", "IK solver", plugins.IK_SOLVERS.builtins)
    assert reg.names() == ["numeric"] and reg.get("numeric") is NumericIK
    fmts = Registry("stiffopt.robot_formats", "robot description format", plugins.ROBOT_FORMATS.builtins)
    assert fmts.names() == ["mjcf", "urdf", "xacro"]


def test_a_third_party_entry_point_cannot_take_a_builtin_name(tmp_path, monkeypatch):
    _install(tmp_path, "stiffopt_squatter", "class NumericIK: pass\n",
             "[stiffopt.ik_solvers]\nnumeric = stiffopt_squatter:NumericIK\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = Registry("stiffopt.ik_solvers", "IK solver", plugins.IK_SOLVERS.builtins)
    with pytest.raises(PluginError, match="'numeric'.*stiffopt-squatter.*built-in of stiffopt") as ei:
        reg.names()
    assert "\n" not in str(ei.value)


def test_the_builtins_conform():
    check_ik_solver(NumericIK, name="numeric")
    fmt = type(format_for(IIWA14_URDF))
    check_robot_format(fmt, IIWA14_URDF)
    check_robot_format(type(format_for(ROOT / "tests/data/menagerie_iiwa14/iiwa14.xml")),
                       ROOT / "tests/data/menagerie_iiwa14/iiwa14.xml", tip="link7")
    check_robot_source(stiffopt.robots.load_iiwa14, "iiwa14")
    check_target_source({"type": "grid", "x": [0.5, 0.6], "y": [0.0, 0.1]})
    check_target_source({"type": "workpiece", "holes": {"count": 3, "spacing": 0.01},
                         "positions": {"x": [0.6], "y": [0.0]}, "orientations": [{"rpy": [0, 0, 0]}]})


# --- robot description formats ---------------------------------------------------------------
def test_a_format_plugin_reads_its_files(demo, iiwa):
    gz = demo / "iiwa14.urdf.gz"
    gz.write_bytes(gzip.compress(IIWA14_URDF.read_bytes()))
    assert format_for(gz).name == "urdf_gz"
    r = stiffopt.Robot.from_file(gz, tip="iiwa_link_ee", joint_compliance={"assume": 1e-4}, geometry=False)
    q = iiwa.display_q
    assert np.allclose(r.fk(q), iiwa.fk(q), atol=1e-12) and r.joint_names == iiwa.joint_names
    mod = sys.modules["stiffopt_demo_plugins"]
    check_robot_format(mod.GzipURDF, gz, tip="iiwa_link_ee")
    # the built-ins are unchanged by it; the message for a file no format reads lists the plugin's ending
    assert format_for(IIWA14_URDF).name == "urdf"
    bad = demo / "x.xml"
    bad.write_text("<html/>")
    with pytest.raises(StiffoptError, match=r"expected <robot> \(URDF\) or <mujoco> \(MJCF\).*\.urdf\.gz"):
        stiffopt.Robot.from_file(bad)


def test_a_broken_format_plugin_is_one_warning_and_stops_nothing(tmp_path, monkeypatch, iiwa):
    _install(tmp_path, "stiffopt_badformat", "class Sdf: pass\n",
             "[stiffopt.robot_formats]\nsdf = stiffopt_badformat:Sdf\nvendor = stiffopt_no_such_module_xyz:Fmt\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    plugins.ROBOT_FORMATS.refresh()
    try:
        with pytest.warns(UserWarning) as rec:
            r = stiffopt.Robot.from_file(IIWA14_URDF, tip="iiwa_link_ee", joint_compliance={"assume": 1e-4},
                                         geometry=False)
        msgs = [str(w.message) for w in rec]
        assert any("format plugin 'sdf'" in m and "not a RobotFormat subclass" in m for m in msgs), msgs
        assert any("format plugin 'vendor'" in m and "failed to load" in m for m in msgs), msgs
        assert all("\n" not in m for m in msgs)
        assert np.allclose(r.fk(iiwa.display_q), iiwa.fk(iiwa.display_q))
    finally:
        monkeypatch.undo()
        plugins.ROBOT_FORMATS.refresh()


# --- IK solvers ------------------------------------------------------------------------------------
def test_an_ik_plugin_is_selected_by_name(demo, iiwa):
    from stiffopt.config import SearchSpec
    from stiffopt.metrics import get_metric
    from stiffopt.optimise import Task, optimise
    from stiffopt.testing import example_process

    solver = ik_solver("polished", max_iter=30, margin=0.02)
    mod = sys.modules["stiffopt_demo_plugins"]  # imported by the registry, not by the test
    assert isinstance(solver, mod.PolishedIK)
    check_ik_solver(mod.PolishedIK, iiwa, name="polished")
    opts = SearchSpec.model_validate({"ik": "polished", "starts": 16}).build()
    assert opts.ik == "polished"
    T = iiwa.fk(iiwa.display_q)
    res = optimise(iiwa, Task(T, free_rotation=True), get_metric("tolerance"), example_process("fixed"), options=opts)
    assert res.reachable and np.allclose(iiwa.fk(res.best.q)[:3, 3], T[:3, 3], atol=1e-6)


def test_the_default_ik_is_numeric_and_files_need_no_key():
    from stiffopt.config import SearchSpec

    spec = SearchSpec()
    assert spec.ik == "numeric" and "ik" not in spec.model_dump(exclude_defaults=True)
    a = ik_solver(spec.build().ik, max_iter=40, margin=0.02, stall=10)
    assert a == NumericIK(max_iter=40, margin=0.02, stall=10) == ik_solver(None, max_iter=40, margin=0.02, stall=10)
    own = NumericIK(max_iter=3)
    assert ik_solver(own, max_iter=40, margin=0.0) is own  # an object is used as it is


def test_an_unknown_ik_name_is_one_line_with_a_suggestion():
    from pydantic import ValidationError

    from stiffopt.config import SearchSpec
    from stiffopt.configfile import format_validation_error

    with pytest.raises(ValidationError) as ei:
        SearchSpec.model_validate({"ik": "nmeric"})
    msg = format_validation_error(ei.value, SearchSpec)
    assert msg.startswith("ik: unknown IK solver 'nmeric'; did you mean 'numeric'?") and "\n" not in msg
    with pytest.raises(InputError, match="search option ik: unknown IK solver 'analytic'"):
        SearchOptions(ik="analytic")


def test_a_bad_ik_plugin_is_one_line_naming_it(demo):
    with pytest.raises(PluginError, match="IK solver plugin 'not_a_solver'.*not an IKSolver subclass") as ei:
        ik_solver("not_a_solver", max_iter=10, margin=0.0)
    assert "\n" not in str(ei.value)
    with pytest.warns(UserWarning, match="'missing_module'.*failed to load"):
        with pytest.raises(UnknownNameError, match="IK solver plugin 'missing_module' is installed but failed") as ei:
            ik_solver("missing_module", max_iter=10, margin=0.0)
    assert "polished" in str(ei.value)


def test_check_ik_solver_catches_a_solver_that_misses(iiwa):
    class Lazy(IKSolver):
        def solve(self, robot, T, seeds):
            return np.array(seeds, float), np.ones(len(seeds), bool)  # claims success, never moves

    with pytest.raises(AssertionError, match="misses its pose"):
        check_ik_solver(Lazy, iiwa)


# --- target sources ---------------------------------------------------------------------------------
STUDY = {
    "process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                "wrench": {"type": "fixed", "force": [0, 0, -50]}},
    "metrics": ["tolerance"],
}


def test_a_target_source_plugin_expands_in_a_study(demo):
    from stiffopt.study import study_from_dict

    with pytest.warns(UserWarning, match="'bad_targets' is not usable"):
        s = study_from_dict({**STUDY, "targets": [{"type": "ring", "count": 6, "radius": 0.05},
                                                  {"type": "list", "poses": [{"xyz": [0.5, 0.0, 0.3]}]}]})
    ts = s.targets()
    assert len(ts) == 7 and ts.source_types == ["ring", "list"]
    ring = ts.T_base_target[ts.source == 0]
    assert np.allclose(np.linalg.norm(ring[:, :2, 3] - [0.55, 0.0], axis=1), 0.05)
    assert np.allclose(ring[:, :3, 2], [0, 0, -1])  # tool down
    assert s.normalised()["targets"][0] == {"type": "ring", "count": 6, "radius": 0.05}
    check_target_source({"type": "ring", "count": 4, "radius": 0.1})


def test_target_source_errors_are_one_line(demo):
    from stiffopt.study import study_from_dict

    def err(targets):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with pytest.raises(StiffoptError) as ei:
                study_from_dict({**STUDY, "targets": targets}, name="cfg.yaml")
        assert "\n" not in str(ei.value)
        return str(ei.value)

    assert err([{"type": "ring", "count": 6, "radiu": 0.05}]).startswith("cfg.yaml: targets[0].radiu: unknown key")
    assert "unknown target type 'rnig'; did you mean 'ring'" in err([{"type": "rnig"}])
    assert "unknown target type 'gird'; did you mean 'grid'" in err([{"type": "gird"}])
    msg = err([{"type": "bad_targets"}])
    assert "target type plugin 'bad_targets' is not usable" in msg and "Literal['bad_targets']" in msg


def test_check_target_source_catches_a_bad_source(demo):
    from typing import Literal

    from stiffopt.study.target_source import Placed, TargetSourceSpec

    class Skewed(TargetSourceSpec):
        type: Literal["skewed"]

        def expand(self, base_dir):
            T = np.eye(4)
            T[:3, :3] *= 2.0  # not a rotation
            yield Placed(0, 0, "a", np.eye(4), np.zeros(3), T[None])

    with pytest.raises(AssertionError, match="not a finite rigid transform"):
        check_target_source(Skewed(type="skewed"))
