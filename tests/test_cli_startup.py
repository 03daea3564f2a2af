"""CLI start-up (issue 16): a command imports only its own module; --help lists every command;
--version. Times are measured in benchmarks/bench_cli.py, never asserted here."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import stiffopt
from stiffopt.cli import COMMANDS, MODULES, SUMMARIES, main

HOLE = str(Path(__file__).resolve().parents[1] / "examples" / "drill_hole.yaml")


def test_command_map_matches_the_modules():
    """Every registered command is in COMMANDS under the module that registers it, and back."""
    import typer

    from stiffopt.cli import app  # every command module loaded

    assert set(typer.main.get_command(app).commands) == set(COMMANDS)
    for c in app.registered_commands:
        assert COMMANDS[c.name] == c.callback.__module__.rsplit(".", 1)[1], c.name
    assert {g.name for g in app.registered_groups} == {"plot"}
    assert set(COMMANDS.values()) == set(MODULES)


def _run(code: str) -> str:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_one_command_imports_only_its_module():
    """`stiffopt optimise` in a fresh process: no other command module, no numba, scipy,
    matplotlib, dask, study or viewer code."""
    out = _run(
        "import sys, io, contextlib\n"
        "from stiffopt.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    rc = main(['optimise', {HOLE!r}, '--starts', '8'])\n"
        "assert rc == 0, rc\n"
        "print(' '.join(sorted(sys.modules)))\n")
    mods = set(out.split())
    loaded = {m.rsplit(".", 1)[1] for m in mods if m.startswith("stiffopt.cli.") and m.endswith("_cmds")}
    assert loaded == {"optimise_cmds"}
    for heavy in ("numba", "scipy", "matplotlib", "dask", "stiffopt.study", "stiffopt.viewer"):
        assert heavy not in mods, heavy


def test_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert name in out, name
    assert "--version" in out


def test_help_imports_no_command_module():
    """`stiffopt --help`, no arguments and an unknown command list the commands from SUMMARIES:
    no command module (and none of the layers they import) is loaded."""
    for args in (["--help"], [], ["optimze"]):
        out = _run("import sys, io, contextlib\n"
                   "from stiffopt.cli import main\n"
                   "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
                   f"    main({args!r})\n"
                   "print(' '.join(sorted(sys.modules)))\n")
        mods = set(out.split())
        assert not [m for m in mods if m.startswith("stiffopt.cli.") and m.endswith("_cmds")], args
        for layer in ("stiffopt.config", "stiffopt.optimise", "stiffopt.study", "stiffopt.identify"):
            assert layer not in mods, (args, layer)
        assert args == ["optimze"] or "pydantic" not in mods  # (typer's usage error loads it)


def test_summaries_are_one_line_per_command(capsys):
    assert list(SUMMARIES) == list(COMMANDS)
    for name, text in SUMMARIES.items():
        assert "\n" not in text and 0 < len(text) <= 52, name
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if any(f" {n} " in ln for n in COMMANDS)]
    assert [ln.split()[1] for ln in rows] == list(COMMANDS)  # in COMMANDS order, one line each
    for name, text in SUMMARIES.items():
        assert text in out, name


def test_unknown_command_suggests_the_nearest(capsys):
    assert main(["optimze"]) == 2
    assert "Did you mean 'optimise'" in capsys.readouterr().err


def test_the_app_runs_a_command_whose_module_is_not_loaded():
    """Calling the typer app directly (not through main) with a command whose module is not
    imported yet imports it and runs the real command."""
    out = _run("import sys, io, json, contextlib\n"
               "from stiffopt.cli._app import app\n"
               "buf = io.StringIO()\n"
               "with contextlib.redirect_stdout(buf):\n"
               "    app(['metrics', '--json'], standalone_mode=False)\n"
               "print(json.dumps([len(json.loads(buf.getvalue())), 'stiffopt.cli.metrics_cmds' in sys.modules]))\n")
    n, loaded = json.loads(out.splitlines()[-1])
    assert n >= 5 and loaded


@pytest.mark.parametrize("args", [["--version"], ["--limit", "targets=10", "--version"]])
def test_version(capsys, args):
    assert main(args) == 0
    assert capsys.readouterr().out.strip() == f"stiffopt {stiffopt.__version__}"


def test_version_needs_no_command_module():
    out = _run("import sys\nfrom stiffopt.cli import main\nassert main(['--version']) == 0\n"
               "print(json.dumps(sorted(m for m in sys.modules if m.startswith(('typer', 'stiffopt.cli.')))))"
               .replace("import sys", "import sys, json"))
    assert json.loads(out.splitlines()[-1]) == []


def test_collision_only_geometry_reads_no_visual_mesh(tmp_path):
    """geometry="collision" (what `stiffopt optimise` loads): the same collision model, no
    visual geometry and no warning about missing visual meshes; anything else is refused."""
    import re
    import shutil
    import warnings

    from stiffopt.description import MissingMeshWarning

    src = Path(__file__).parent / "data" / "menagerie_iiwa14" / "iiwa14.xml"  # visual meshes absent
    kw = dict(tip="link7", joint_compliance={"assume": 1e-4})
    with pytest.warns(MissingMeshWarning, match="visual mesh"):
        stiffopt.Robot.from_file(src, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingMeshWarning)  # the visual meshes are not looked for
        coll = stiffopt.Robot.from_file(src, geometry="collision", **kw)
    assert coll.visual_model.ngeoms == 0 and coll.collision_model.ngeoms == 46
    shutil.copy(src, tmp_path / "iiwa14.xml")  # with readable visual meshes
    (tmp_path / "assets").mkdir()
    cube = "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
    for f in re.findall(r'mesh file="([^"]+)"', src.read_text()):
        (tmp_path / "assets" / f).write_text(cube)
    full = stiffopt.Robot.from_file(tmp_path / "iiwa14.xml", **kw)
    coll = stiffopt.Robot.from_file(tmp_path / "iiwa14.xml", geometry="collision", **kw)
    assert full.visual_model.ngeoms >= 13 and coll.visual_model.ngeoms == 0
    assert [(g.name, g.placement.homogeneous.tolist()) for g in coll.collision_model.geometryObjects] == \
        [(g.name, g.placement.homogeneous.tolist()) for g in full.collision_model.geometryObjects]
    with pytest.raises(stiffopt.InputError, match="geometry"):
        stiffopt.Robot.from_file(src, geometry="visual", **kw)
