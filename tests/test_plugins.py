"""Plugin registries (thesis G.1): entry-point discovery, failures, suggestions, the example plugin."""

import subprocess
import sys
import textwrap
import warnings
from importlib import metadata

import numpy as np
import pytest

from stiffopt import metrics, plugins
from stiffopt.errors import IncompatibleError, UnknownNameError
from stiffopt.plugins import PluginError, Registry
from stiffopt.process import FixedWrench, GaussianWrench, Process, cylinder
from stiffopt.testing import check_metric

GROUP = "stiffopt.metrics"


def ep(name, value, group=GROUP):
    return metadata.EntryPoint(name=name, value=value, group=group)


@pytest.fixture
def fake_eps(monkeypatch):
    """Replace entry-point discovery by a mutable list; counts the scans."""
    state = {"eps": [], "calls": 0}

    def entry_points(group=None, **kw):
        state["calls"] += 1
        return [e for e in state["eps"] if e.group == group]

    monkeypatch.setattr(plugins.metadata, "entry_points", entry_points)
    return state


# --- built-ins register through entry points like any plugin ----------------------------------
def test_builtins_are_declared_as_entry_points():
    eps = {e.name: e.value for e in metadata.entry_points(group=GROUP)}
    for name in ("tolerance", "relative_tolerance", "expected_tolerance", "probability_within",
                 "isometry", "translational_isometry", "determinant", "desired_stiffness",
                 "axial_compliance", "screw_compliance", "eigen"):
        assert eps[name].startswith("stiffopt.metrics."), name
    procs = {e.name: e.value for e in metadata.entry_points(group="stiffopt.processes")}
    assert procs["drilling"] == "stiffopt.process.process:drilling"


def test_importing_stiffopt_does_not_scan_entry_points():
    code = textwrap.dedent("""
        from importlib import metadata
        calls = []
        real = metadata.entry_points
        # stiffopt's groups only (pydantic scans its own "pydantic" group when a first model is built)
        metadata.entry_points = lambda *a, **k: (str(k.get("group", "")).startswith("stiffopt")
                                                 and calls.append(k)) or real(*a, **k)
        import stiffopt, stiffopt.metrics, stiffopt.process, stiffopt.testing, stiffopt.plugins
        assert not calls, calls
        stiffopt.metrics.metric_names()
        assert calls, "first lookup must scan"
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# --- registry behaviour with monkeypatched entry points ---------------------------------------
def test_discovery_is_lazy_and_cached_and_refreshable(fake_eps):
    fake_eps["eps"] = [ep("tolerance", "stiffopt.metrics.toleranced:ToleranceMetric")]
    reg = Registry(GROUP, "metric")
    assert fake_eps["calls"] == 0  # nothing scanned at construction
    assert reg.names() == ["tolerance"]
    assert fake_eps["calls"] == 1
    reg.names()
    reg.get("tolerance")
    assert fake_eps["calls"] == 1  # cached
    fake_eps["eps"].append(ep("isometry", "stiffopt.metrics.spectral:IsometryMetric"))
    assert "isometry" not in reg.names()  # not seen until refreshed
    reg.refresh()
    assert reg.names() == ["isometry", "tolerance"]
    assert fake_eps["calls"] == 2
    assert reg.get("isometry") is metrics.IsometryMetric


def test_duplicate_name_is_an_error(fake_eps):
    fake_eps["eps"] = [ep("tolerance", "stiffopt.metrics.toleranced:ToleranceMetric"),
                       ep("tolerance", "someone_else.metrics:Tolerance")]
    reg = Registry(GROUP, "metric")
    with pytest.raises(PluginError, match="'tolerance' is declared twice") as ei:
        reg.names()
    assert "\n" not in str(ei.value)


def test_broken_plugin_is_a_warning_not_a_crash(fake_eps):
    fake_eps["eps"] = [ep("tolerance", "stiffopt.metrics.toleranced:ToleranceMetric"),
                       ep("broken", "stiffopt_no_such_module_xyz:Metric")]
    reg = Registry(GROUP, "metric")
    with pytest.warns(UserWarning, match="metric plugin 'broken'.*failed to load"):
        loaded = reg.load_all()
    assert list(loaded) == ["tolerance"]
    assert reg.names() == ["tolerance"]  # the broken one is left out afterwards
    with pytest.warns(UserWarning):
        with pytest.raises(UnknownNameError, match="installed but failed to load"):
            reg.get("broken")
    assert reg.get("tolerance") is metrics.ToleranceMetric


def test_unknown_name_lists_installed_and_suggests(fake_eps):
    fake_eps["eps"] = [ep("tolerance", "stiffopt.metrics.toleranced:ToleranceMetric"),
                       ep("relative_tolerance", "stiffopt.metrics.toleranced:RelativeToleranceMetric")]
    reg = Registry(GROUP, "metric")
    with pytest.raises(UnknownNameError) as ei:
        reg.get("tolerence")
    msg = str(ei.value)
    assert msg.startswith("unknown metric 'tolerence'; did you mean 'tolerance'")
    assert "(valid: relative_tolerance, tolerance)" in msg and "\n" not in msg


def test_get_metric_goes_through_the_registry(fake_eps, monkeypatch):
    fake_eps["eps"] = [ep("only_one", "stiffopt.metrics.spectral:DeterminantMetric")]
    monkeypatch.setattr(plugins, "METRICS", Registry(GROUP, "metric"))
    assert metrics.metric_names() == ["only_one"]
    assert isinstance(metrics.get_metric("only_one"), metrics.DeterminantMetric)
    with pytest.raises(UnknownNameError, match="unknown metric 'tolerance'.*valid: only_one"):
        metrics.get_metric("tolerance")


def test_manual_register_and_duplicate(fake_eps):
    fake_eps["eps"] = [ep("tolerance", "stiffopt.metrics.toleranced:ToleranceMetric")]
    reg = Registry(GROUP, "metric")

    class Mine(metrics.ToleranceMetric):
        name = "mine"

    reg.register("mine", Mine)
    assert reg.get("mine") is Mine and "mine" in reg.names()
    with pytest.raises(PluginError, match="already registered"):
        reg.register("tolerance", Mine)
    reg.unregister("mine")
    assert "mine" not in reg.names()


def test_incompatible_plugin_combination_is_refused():
    m = metrics.get_metric("probability_within")
    import stiffopt

    robot = stiffopt.load_robot("iiwa14")
    with pytest.raises(IncompatibleError, match="probability_within.*gaussian.*fixed"):
        m.check_compatible(robot, Process(cylinder(1e-3, 5e-3), FixedWrench([0, 0, -50])))


# --- the example third-party plugin (examples/plugin_example) ---------------------------------
def _example_installed():
    try:
        metadata.distribution("stiffopt-example-metric")
    except metadata.PackageNotFoundError:
        return False
    return True


@pytest.mark.skipif(not _example_installed(), reason="examples/plugin_example is not installed")
def test_example_plugin_loads_through_the_registry():
    import stiffopt

    plugins.METRICS.refresh()
    assert "lateral_deflection" in metrics.metric_names()
    m = metrics.get_metric("lateral_deflection")
    assert type(m).__module__ == "stiffopt_example_metric"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_metric(type(m))
    robot = stiffopt.load_robot("iiwa14")
    q = np.array([0.0, 0.6, 0.0, -1.3, 0.0, 0.9, 0.0])
    p = Process(cylinder(0.5e-3, 5e-3), GaussianWrench([0, 0, -50, 0, 0, 0], std=[0, 0, 5, 0, 0, 0]))
    v = m.evaluate(robot, q, p)
    dX = robot.compliance(q, axes="tcp") @ p.wrench.mean
    assert np.isclose(v, np.hypot(dX[0], dX[1]))


# --- check_metric catches broken metrics ------------------------------------------------------
class _Good(metrics.Metric):
    name = "good"
    better = "lower"
    description = "C_x[0, 0] at the TCP"

    def compute(self, C, process):
        return C[..., 0, 0]


class _BadBetter(_Good):
    better = "best"


class _NotBatched(_Good):
    def compute(self, C, process):
        return np.asarray(C[..., 0, 0].sum())  # collapses the batch


class _WrongCost(_Good):
    better = "higher"

    def cost(self, robot, q, process=None, *, check=True):
        return self.evaluate(robot, q, process)  # forgot the sign flip


class _NoRefusal(_Good):
    requires_wrench = ("gaussian",)

    def check_compatible(self, robot, process):
        return None  # accepts anything, despite its declaration


class _MutatesQ(_Good):
    def evaluate(self, robot, q, process=None, *, check=True):
        q[..., 0] += 0.0 if np.ndim(q) == 1 else 1e-3
        return super().evaluate(robot, q, process, check=check)


def test_check_metric_accepts_a_good_metric():
    check_metric(_Good)
    check_metric(_Good())


@pytest.mark.parametrize("bad, match", [
    (_BadBetter, "better must be 'lower' or 'higher'"),
    (_NotBatched, r"must return shape \(4,\)"),
    (_WrongCost, "cost must equal minus the value"),
    (_NoRefusal, "must raise IncompatibleError, but it was accepted"),
    (_MutatesQ, "modified the configurations"),
    (object, "must subclass stiffopt.metrics.Metric"),
])
def test_check_metric_rejects_broken_metrics(bad, match):
    with pytest.raises(AssertionError, match=match):
        check_metric(bad)
