"""Robot descriptions as untrusted data (issue 25, items 1 and 2).

* xacro is expanded by a whitelist evaluator in a bounded child process: the issue's escape and
  its variants run nothing; files outside the description's folder and packages are not read;
  the environment is read only by opt-in and every value read is in the study's input record;
  exponent, string and macro bombs end with one line.
* The third-party xacro files (ros-industrial's ur5, Franka's fr3/fer/fp3) expand to exactly the
  URDF the xacro package's own evaluator gave (tests/data/xacro_reference, written before).
* Sizes are checked before Pinocchio: a 100,000-link URDF is refused (it segfaulted Pinocchio),
  so are deep nesting and files over the size limit; urdfdom's C++ "Error:" lines are folded
  into the one error line instead of being printed before it.
"""

from __future__ import annotations

import runpy
import shutil
import warnings
from pathlib import Path

import pytest

import stiffopt
from stiffopt import limits
from stiffopt.cli import main
from stiffopt.description import (
    check_sizes,
    expand_xacro,
    package_search_dirs,
    prepare_description,
)
from stiffopt.errors import FileFormatError, LimitError, StiffoptError, StoreError

pytest.importorskip("xacro")

DATA = Path(__file__).parent / "data"
REF = DATA / "xacro_reference"
HEAD = '<?xml version="1.0"?>\n<robot xmlns:xacro="http://wiki.ros.org/xacro" name="x">\n'
TAIL = '<link name="base"/>\n</robot>\n'


def _xacro(folder: Path, body: str, name: str = "r.xacro") -> Path:
    p = folder / name
    p.write_text(HEAD + body + TAIL)
    return p


def _one_line(exc: BaseException) -> str:
    s = str(exc)
    assert "\n" not in s, s
    assert "Traceback" not in s
    return s


def _cli(capsys, args) -> tuple[int, str]:
    capsys.readouterr()
    rc = main(args)
    err = capsys.readouterr().err
    return rc, err


# ------------------------------------------------------------------ same URDF as before
_CASES = runpy.run_path(str(REF / "generate.py"), run_name="reference")["CASES"]


@pytest.mark.parametrize("case", sorted(_CASES))
def test_third_party_xacro_expands_exactly_as_before(case):
    """ros-industrial's ur5 and Franka's fr3/fer/fp3 (with the hand, a prefix, self-collision
    links, ros2_control, the cobot pump) give byte for byte the URDF that xacro's own evaluator
    gave before the safe one (references written by the unmodified code)."""
    rel, args = _CASES[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        text = expand_xacro(DATA / rel, args or None, package_search_dirs())
    ref = (REF / f"{case}.urdf").read_text()
    assert text.replace(str(DATA.resolve()), "@DATA@") == ref


def test_franka_fr3_loads_with_its_yaml_parameters():
    """The expanded fr3 is a 7-joint arm (joint limits and kinematics from its YAML files)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = stiffopt.Robot.from_file(DATA / "franka_description" / "robots" / "fr3" / "fr3.urdf.xacro",
                                     tip="fr3_link8", joint_compliance={"assume": 1e-4}, geometry=False)
    assert r.joint_names == tuple(f"fr3_joint{i}" for i in range(1, 8))
    assert r.upper[3] == pytest.approx(-0.1518)  # joint4's upper limit from joint_limits.yaml


# ------------------------------------------------------------------ code execution
ISSUE_ESCAPE = ("${python.vars([c for c in python.vars(python.type)['__subclasses__'](python.type(0).mro()[1]) "
                "if 'catch_warnings' in python.str(c)][0]()._module)['__builtins__']['__import__']('os')"
                ".system('touch PWNED')}")

ESCAPES = {
    "issue": ISSUE_ESCAPE,
    "attribute chain": "${(1).__class__.__mro__[1].__subclasses__()}",
    "attribute of a string": "${''.__class__.__base__}",
    "method of a number": "${(1).conjugate()}",
    "list comprehension": "${[c for c in python.range(3)]}",
    "generator": "${python.list(c for c in [1])}",
    "lambda": "${(lambda: 0)()}",
    "f-string": "${f'{1}'}",
    "str.format": "${'{0}'.format(1)}",
    "__import__": "${__import__('os').system('touch PWNED')}",
    "__builtins__": "${__builtins__}",
    "getattr": "${getattr(math, 'pi')}",
    "python.type": "${python.type(0)}",
    "python.vars": "${python.vars(math)}",
    "python.eval": "${python.eval('1')}",
    "python.open": "${python.open('/etc/hostname')}",
    "namespace dict": "${math.__dict__}",
    "function globals": "${xacro.load_yaml.__globals__}",
    "xacro internals": "${xacro.substitution_args_context}",
    "map over a type": "${python.list(python.map(python.type, [1]))}",
    "walrus": "${(x := 1)}",
    "dict literal": "${ {1: 2} }",
    "star args": "${max(*[1, 2])}",
    "subscript of a function": "${len[0]}",
    "$(eval) builtins": "$(eval __import__)",
    "$(eval) comprehension": "$(eval [c for c in ''.__class__.__mro__])",
    "$(eval) attribute": "$(eval ''.__class__)",
}


@pytest.mark.parametrize("name", sorted(ESCAPES))
def test_an_escape_runs_nothing_and_is_one_line(tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    p = _xacro(tmp_path, f'<link name="{ESCAPES[name]}"/>\n')
    with pytest.raises(FileFormatError) as ei:
        expand_xacro(p, None, [])
    msg = _one_line(ei.value)
    assert "could not be expanded" in msg and repr(str(p)) in msg
    assert not (tmp_path / "PWNED").exists()


def test_the_issue_escape_through_the_cli(tmp_path, monkeypatch, capsys):
    """`stiffopt compliance --robot evil.xacro`: exit 2, one line, no file created."""
    monkeypatch.chdir(tmp_path)
    p = _xacro(tmp_path, f'<xacro:property name="p" value="{ISSUE_ESCAPE}"/><link name="${{p}}"/>\n',
               "evil.xacro")
    rc, err = _cli(capsys, ["compliance", "--robot", str(p)])
    assert rc == 2 and err.count("\n") == 1 and err.startswith("error: ") and "Traceback" not in err
    assert "'python.vars' is not available" in err
    assert not (tmp_path / "PWNED").exists()


def test_the_documented_expression_language_still_works(tmp_path):
    """What a xacro file may contain (docs/robots.md, "Trust"): each of these evaluates as xacro's
    own evaluator would."""
    (tmp_path / "p.yaml").write_text("arm: {length: 0.3, name: a1, angles: !degrees 90}\nlist: [1, 2, 3]\n")
    (tmp_path / "inc.xacro").write_text(HEAD.replace(' name="x"', "") +
                                        '<xacro:property name="w" value="0.05"/></robot>\n')
    exprs = {
        "pi": ("${pi/2}", str(3.141592653589793 / 2)),
        "radians": ("${radians(90)}", str(3.141592653589793 / 2)),
        "math ns": ("${math.cos(0) + math.sqrt(4)}", "3.0"),
        "power": ("${2**10 + 2**-1}", "1024.5"),
        "ints": ("${int('7') * 3 // 2 % 5}", "0"),
        "compare": ("${1 &lt; 2 &lt;= 2 and not 3 == 4}", "True"),
        "ifexp": ("${'a' if 0 else 'b'}", "b"),
        "strings": ("${'%s_link' % 'left' + str(2)}", "left_link2"),
        "split": ("${'1 2 3'.split(' ')[1]}", "2"),
        "methods": ("${' X '.strip().lower().replace('x', 'y')}", "y"),
        "join": ("${'-'.join(['a', 'b'])}", "a-b"),
        "builtins": ("${max(1, 2) + min([3, 4]) + python.abs(-1) + len('ab') + round(1.26, 1)}", "9.3"),
        "python ns": ("${python.sorted([3, 1])[0] + python.sum(python.range(4))}", "7"),
        "map": ("${python.list(python.map(float, '1 2'.split()))}", "[1.0, 2.0]"),
        "slices": ("${'abcdef'[1:4:2]}", "bd"),
        "yaml": ("${xacro.load_yaml('p.yaml')['arm'].length * 2}", "0.6"),
        "yaml dotted": ("${xacro.load_yaml('p.yaml').arm.name}", "a1"),
        "yaml units": ("${xacro.load_yaml('p.yaml').arm.angles}", str(3.141592653589793 / 2)),
        "yaml list": ("${xacro.load_yaml('p.yaml')['list'][-1]}", "3"),
        "yaml keys": ("${python.sorted(xacro.load_yaml('p.yaml').keys())}", "['arm', 'list']"),
        "include ns": ("${inc.w * 2}", "0.1"),
        "arg": ("${xacro.arg('reach')}", "0.5"),
        "$(arg)": ("$(arg reach)", "0.5"),
        "$(eval)": ("$(eval 1 + 2 * n)", "7"),
        "tokenize": ("${xacro.tokenize('a,b;c')}", "['a', 'b', 'c']"),
        "in": ("${'y' in 'xyz' and 2 in [1, 2]}", "True"),
        "bool": ("${bool(0) or True}", "True"),
        "none": ("${None is None}", "True"),
    }
    body = '<xacro:arg name="reach" default="0.1"/><xacro:arg name="n" default="1"/>\n'
    body += '<xacro:include filename="inc.xacro" ns="inc"/>\n'
    body += "".join(f'<link name="l{i}"><v x="{e}"/></link>\n' for i, (e, _) in enumerate(exprs.values()))
    p = _xacro(tmp_path, body)
    import xml.etree.ElementTree as ET

    text = expand_xacro(p, {"reach": "0.5", "n": "3"}, [])
    # oracle: xacro's own (unsafe) evaluator on this benign file gives the same document
    import xacro

    assert text == xacro.process_file(str(p), mappings={"reach": "0.5", "n": "3"}).toxml()
    root = ET.fromstring(text)
    got = {link.get("name"): link.find("v").get("x") for link in root.iter("link") if link.find("v") is not None}
    for i, (name, (_, want)) in enumerate(exprs.items()):
        assert got[f"l{i}"] == want, name


# ------------------------------------------------------------------ bombs
@pytest.mark.parametrize("expr, what", [
    ("${9**9**9}", "bits"), ("${2**100000}", "bits"), ("${int('9' * 4000)}", "bits"),
    ("${'a' * 10**9}", "longer than the limit"), ("${[0] * 10**9}", "longer than the limit"),
    ("${'%999999999d' % 1}", "width"), ("${'%*d' % (10**9, 1)}", "'*'"),
    ("${'ab'.replace('', 'x' * 900000)}", "longer than the limit"),
    ("${python.range(10**12)}", "range()"), ("${math.factorial(10**6)}", "not available"),
])
def test_size_bombs_in_expressions_are_refused_before_they_are_computed(tmp_path, expr, what):
    p = _xacro(tmp_path, f'<link name="{expr}"/>\n')
    with pytest.raises(FileFormatError) as ei:
        expand_xacro(p, None, [])
    assert what in _one_line(ei.value)


def _macro_bomb(levels: int = 10, fan: int = 10, element: str = "link") -> str:
    body = f'<xacro:macro name="m0" params="n"><{element} name="l${{n}}"/></xacro:macro>\n'
    for i in range(1, levels + 1):
        calls = "".join(f'<xacro:m{i - 1} n="${{n}}_{j}"/>' for j in range(fan))
        body += f'<xacro:macro name="m{i}" params="n">{calls}</xacro:macro>\n'
    return body + f'<xacro:m{levels} n="0"/>\n'


def test_a_macro_bomb_of_a_billion_links_stops_at_the_joints_limit(tmp_path):
    """10 levels of 10 calls (10^10 links): refused when the links produced pass the joints
    limit (default 200), in one line naming the limit to raise."""
    p = _xacro(tmp_path, _macro_bomb())
    with limits.raised(joints=50):  # the same check, reached sooner
        with pytest.raises(LimitError) as ei:
            expand_xacro(p, None, [])
    msg = _one_line(ei.value)
    assert "more than 216 <link> and <joint> elements" in msg and "--limit joints=N" in msg


def test_a_macro_bomb_of_other_elements_ends_at_the_call_or_time_limit(tmp_path):
    p = _xacro(tmp_path, _macro_bomb(element="gazebo"))
    with limits.raised(joints=50, xacro_seconds=2):
        with pytest.raises(LimitError) as ei:
            expand_xacro(p, None, [])
    msg = _one_line(ei.value)
    assert "more than 1000 macro calls" in msg or "took more than 2 s" in msg


def test_a_macro_that_calls_itself_is_one_line(tmp_path):
    p = _xacro(tmp_path, '<xacro:macro name="r"><xacro:r/></xacro:macro><xacro:r/>\n')
    with pytest.raises(FileFormatError) as ei:
        expand_xacro(p, None, [])
    assert "nested too deeply" in _one_line(ei.value)


def test_the_expansion_memory_is_bounded(tmp_path):
    """Strings just under the per-string limit, many times: the child's memory limit ends it."""
    body = '<xacro:property name="s" value="${\'a\' * 900000}"/>\n'
    body += "".join(f'<link name="m{i}" a="${{s}}"/>\n' for i in range(400))
    p = _xacro(tmp_path, body)
    with limits.raised(xacro_mib=300, description_mib=2000):
        with pytest.raises(LimitError) as ei:
            expand_xacro(p, None, [])
    assert "xacro_mib" in _one_line(ei.value)


# ------------------------------------------------------------------ file reads
SECRET = "s3cr3t-c0ntent"


@pytest.fixture
def secret(tmp_path):
    d = tmp_path / "private"
    d.mkdir()
    (d / "secret.yaml").write_text(f"tip: {SECRET}\n")
    (d / "secret.xacro").write_text(HEAD.replace(' name="x"', "") + f'<link name="{SECRET}"/></robot>\n')
    robot = tmp_path / "robot"
    robot.mkdir()
    return d, robot


@pytest.mark.parametrize("how", ["yaml absolute", "yaml dotdot", "yaml symlink", "include absolute",
                                 "include dotdot", "include symlink", "include glob", "find home",
                                 "folder symlink"])
def test_no_file_outside_the_description_and_its_packages_is_read(secret, how):
    d, robot = secret
    ya, xa = str(d / "secret.yaml"), str(d / "secret.xacro")
    (robot / "link.yaml").symlink_to(ya)
    (robot / "link.xacro").symlink_to(xa)
    (robot / "sub").symlink_to(d)
    body = {
        "yaml absolute": f"<link name=\"${{xacro.load_yaml('{ya}')['tip']}}\"/>",
        "yaml dotdot": "<link name=\"${xacro.load_yaml('../private/secret.yaml')['tip']}\"/>",
        "yaml symlink": "<link name=\"${xacro.load_yaml('link.yaml')['tip']}\"/>",
        "include absolute": f'<xacro:include filename="{xa}"/>',
        "include dotdot": '<xacro:include filename="../private/secret.xacro"/>',
        "include symlink": '<xacro:include filename="link.xacro"/>',
        "include glob": f'<xacro:include filename="{d}/*.xacro"/>',
        "find home": f'<xacro:include filename="$(find {d.parent.name})/private/secret.xacro"/>',
        "folder symlink": '<xacro:include filename="sub/secret.xacro"/>',
    }[how]
    p = _xacro(robot, body + "\n")
    with pytest.raises(FileFormatError) as ei:
        expand_xacro(p, None, [])
    msg = _one_line(ei.value)
    assert SECRET not in msg
    assert "outside the description's folder" in msg or "not found" in msg


def test_files_in_the_folder_and_in_package_folders_are_read(secret, tmp_path):
    """The description's folder, a --package-dir and a ROS package above (package.xml) are fine."""
    _, robot = secret
    (robot / "near.yaml").write_text("a: 1\n")
    pkg = tmp_path / "ws" / "my_pkg"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "package.xml").write_text("<package/>")
    (pkg / "urdf" / "part.xacro").write_text(HEAD.replace(' name="x"', "") + '<link name="part"/></robot>\n')
    (pkg / "urdf" / "v.yaml").write_text("b: 2\n")
    body = ("<link name=\"n${xacro.load_yaml('near.yaml').a}\"/>"
            "<link name=\"p${xacro.load_yaml('$(find my_pkg)/urdf/v.yaml').b}\"/>"
            '<xacro:include filename="$(find my_pkg)/urdf/part.xacro"/>\n')
    p = _xacro(robot, body)
    text = expand_xacro(p, None, [tmp_path / "ws"], package_dirs=[tmp_path / "ws"])
    assert 'name="n1"' in text and 'name="p2"' in text and 'name="part"' in text
    # the same package found above the file (a checkout laid out as my_pkg/urdf/robot.xacro)
    q = _xacro(pkg / "urdf", '<xacro:include filename="$(find my_pkg)/urdf/part.xacro"/>\n', "robot.xacro")
    assert 'name="part"' in expand_xacro(q, None, [])


def _laughs(levels: int = 9) -> str:
    ents = '<!ENTITY e0 "aaaaaaaaaa">' + "".join(
        f'<!ENTITY e{i} "{f"&e{i - 1};" * 10}">' for i in range(1, levels))
    return f'<?xml version="1.0"?>\n<!DOCTYPE r [{ents}]>\n'


@pytest.mark.parametrize("case", ["billion laughs", "external entity", "fifo include", "dev zero yaml",
                                  "python yaml tag", "yaml aliases", "find dotdot", "deep parentheses",
                                  "long chain", "element name", "dynamic macro call"])
def test_more_hostile_xacro_files(tmp_path, case):
    """Each one line, nothing run or read, in bounded time."""
    import os

    if case == "billion laughs":
        body, pre = '<link name="&e8;"/>', _laughs()
    elif case == "external entity":
        body, pre = '<link name="a&x;"/>', '<?xml version="1.0"?>\n<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/hostname">]>\n'
    else:
        pre = ""
        if case == "fifo include":
            os.mkfifo(tmp_path / "fifo.xacro")
            body = '<xacro:include filename="fifo.xacro"/>'
        elif case == "dev zero yaml":
            (tmp_path / "z.yaml").symlink_to("/dev/zero")
            body = "<link name=\"${xacro.load_yaml('z.yaml')}\"/>"
        elif case == "python yaml tag":
            (tmp_path / "p.yaml").write_text('a: !!python/object/apply:os.system ["touch PWNED"]\n')
            body = "<link name=\"${xacro.load_yaml('p.yaml')}\"/>"
        elif case == "yaml aliases":  # 10^16 items by reference: str() of it would never end
            lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
            lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 16)]
            (tmp_path / "l.yaml").write_text("\n".join(lines) + "\n")
            body = "<link name=\"${xacro.load_yaml('l.yaml')}\"/>"
        elif case == "find dotdot":
            body = '<xacro:include filename="$(find ..)/x.xacro"/>'
        elif case == "deep parentheses":
            body = '<link name="${' + "(" * 5000 + "1" + ")" * 5000 + '}"/>'
        elif case == "long chain":
            body = '<link name="${' + "+".join(["1"] * 100_000) + '}"/>'
        elif case == "element name":
            body = "<xacro:element xacro:name=\"${''.__class__}\"/>"
        else:
            body = '<xacro:call macro="${python.type(1)}"/>'
    p = tmp_path / "h.xacro"
    p.write_text(pre + HEAD + body + "\n" + TAIL)
    old = os.getcwd()
    os.chdir(tmp_path)
    try:
        with pytest.raises(StiffoptError) as ei:
            expand_xacro(p, None, [])
    finally:
        os.chdir(old)
    msg = _one_line(ei.value)
    assert repr(str(p)) in msg
    assert not (tmp_path / "PWNED").exists()


# ------------------------------------------------------------------ environment
ENV_BODY = '<link name="arm"><visual><origin xyz="0 0 $(optenv ARM_L 0.1575)"/></visual></link>\n'


def test_env_needs_an_opt_in_and_its_value_never_shows(tmp_path, monkeypatch):
    monkeypatch.setenv("ARM_L", "hunter2-value")
    p = _xacro(tmp_path, '<link name="${$(env ARM_L)}"/>\n')
    with pytest.raises(FileFormatError) as ei:
        expand_xacro(p, None, [])
    msg = _one_line(ei.value)
    assert "--xacro-env ARM_L" in msg and "hunter2" not in msg
    # allowed: the value is used, but an error that would quote it shows its name only
    q = _xacro(tmp_path, '<link name="${$(env ARM_L) + 1}"/>\n', "q.xacro")
    with pytest.raises(FileFormatError) as ei:
        expand_xacro(q, None, [], xacro_env=["ARM_L"])
    msg = _one_line(ei.value)
    assert "hunter2" not in msg and "NameError" in msg and "environment variable ARM_L" in msg
    r = _xacro(tmp_path, ENV_BODY, "r2.xacro")
    assert 'xyz="0 0 hunter2-value"' in expand_xacro(r, None, [], xacro_env=["ARM_L"])
    monkeypatch.delenv("ARM_L")
    assert 'xyz="0 0 0.1575"' in expand_xacro(r, None, [], xacro_env=["ARM_L"])  # optenv default
    with pytest.raises(FileFormatError, match="--xacro-env ARM_L"):
        expand_xacro(r, None, [])  # optenv needs the opt-in too


def test_cli_xacro_env_option(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ARM_L", "0.2")
    p = _xacro(tmp_path, '<link name="l1"/><joint name="j1" type="revolute"><parent link="base"/>'
               '<child link="l1"/><origin xyz="0 0 $(env ARM_L)"/><axis xyz="0 0 1"/>'
               '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>\n')
    rc, err = _cli(capsys, ["compliance", "--robot", str(p), "--tip", "l1"])
    assert rc == 2 and err.count("\n") == 1 and "--xacro-env ARM_L" in err
    rc, err = _cli(capsys, ["compliance", "--robot", str(p), "--tip", "l1", "--xacro-env", "ARM_L"])
    assert rc == 0, err
    rc, err = _cli(capsys, ["compliance", "--robot", str(p), "--xacro-env", "1BAD"])
    assert rc == 2 and "not an environment variable name" in err


STUDY = """\
name: envstudy
seed: 1
robot:
  urdf: arm.xacro
  tip: l2
  xacro_env: [ARM_L]
  xacro_args: {reach: "0.3"}
  joint_compliance: [1.0e-4, 1.0e-4]
process:
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
  wrench: {type: fixed, force: [0, 0, -50]}
metrics: [tolerance]
targets:
  - type: list
    poses: [{xyz: [0.3, 0.0, 0.2], z_axis: [0, 0, -1]}]
"""

ARM = ('<xacro:arg name="reach" default="0.3"/>'
       '<link name="l1"/><link name="l2"/>'
       '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>'
       '<origin xyz="0 0 $(optenv ARM_L 0.1575)"/><axis xyz="0 0 1"/>'
       '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
       '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>'
       '<origin xyz="$(arg reach) 0 0"/><axis xyz="0 1 0"/>'
       '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>\n')


def test_a_study_resumed_with_another_env_value_is_refused(tmp_path, monkeypatch):
    from stiffopt.study import load_study, run_study
    from stiffopt.study.store import read_meta

    _xacro(tmp_path, ARM, "arm.xacro")
    (tmp_path / "s.yaml").write_text(STUDY)
    out = tmp_path / "out"
    monkeypatch.setenv("ARM_L", "0.1575")
    run_study(load_study(tmp_path / "s.yaml"), out, workers=1, progress=False)
    rec = read_meta(out).inputs
    assert rec["xacro env ARM_L"].startswith("sha256 ") and "0.1575" not in str(rec)
    assert "xacro arg reach" in rec
    assert run_study(load_study(tmp_path / "s.yaml"), out, workers=1, progress=False).skipped == 1
    monkeypatch.setenv("ARM_L", "0.3")
    with pytest.raises(StoreError) as ei:
        run_study(load_study(tmp_path / "s.yaml"), out, workers=1, progress=False)
    msg = _one_line(ei.value)
    assert "environment variable ARM_L read by the xacro file has another value" in msg
    assert "0.3" not in msg.split("has another value")[1]
    monkeypatch.delenv("ARM_L")  # unset: the default 0.1575 -- still another input than "0.1575" set
    with pytest.raises(StoreError, match="ARM_L"):
        run_study(load_study(tmp_path / "s.yaml"), out, workers=1, progress=False)


# ------------------------------------------------------------------ sizes before parsing
def _chain_urdf(n: int) -> str:
    parts = ['<robot name="big"><link name="l0"/>']
    for i in range(1, n + 1):
        parts.append(f'<link name="l{i}"/><joint name="j{i}" type="revolute"><parent link="l{i - 1}"/>'
                     f'<child link="l{i}"/><origin xyz="0 0 0.01"/><axis xyz="0 0 1"/>'
                     '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
    return "".join(parts) + "</robot>"


def test_a_100000_link_urdf_is_refused_before_pinocchio(tmp_path, capsys):
    """It segfaulted Pinocchio after 33 s; now the count is checked while streaming the file."""
    p = tmp_path / "big.urdf"
    p.write_text(_chain_urdf(100_000))
    with pytest.raises(LimitError) as ei:
        stiffopt.Robot.from_file(p, joint_compliance={"assume": 1e-4}, geometry=False)
    msg = _one_line(ei.value)
    assert "more than 201 links; the limit is 200 joints" in msg and "--limit joints=N" in msg
    rc, err = _cli(capsys, ["compliance", "--robot", str(p)])
    assert rc == 2 and err.count("\n") == 1
    # raising the limit lets a 300-joint chain through (the check is not a fixed cap)
    q = tmp_path / "mid.urdf"
    q.write_text(_chain_urdf(300))
    with pytest.raises(LimitError):
        prepare_description(q)
    with limits.raised(joints=400):
        assert prepare_description(q).xml.count("<joint ") == 300
    # at the limit the robot loads (Pinocchio's memory grows as joints^3: the reason for it)
    r = tmp_path / "fifty.urdf"
    r.write_text(_chain_urdf(50))
    with limits.raised(joints=50):
        assert len(stiffopt.Robot.from_file(r, joint_compliance={"assume": 1e-4}, geometry=False).joint_names) == 50


def test_nesting_and_size_limits(tmp_path):
    deep = "<robot name='d'><link name='a'/>" + "<x>" * 5000 + "</x>" * 5000 + "</robot>"
    with pytest.raises(LimitError, match="nests elements more than 100 deep"):
        check_sizes(deep, tmp_path / "d.urdf", "URDF file", "urdf")
    p = tmp_path / "d.xacro"
    p.write_text(deep.replace("<robot name='d'>", '<robot xmlns:xacro="http://wiki.ros.org/xacro" name="d">'))
    with pytest.raises(LimitError, match="nests elements more than 100 deep"):
        expand_xacro(p, None, [])
    # an MJCF chain nests one body per joint: allowed up to the joints limit
    mj = "<mujoco><worldbody>" + "<body><joint/>" * 150 + "</body>" * 150 + "</worldbody></mujoco>"
    check_sizes(mj, tmp_path / "m.xml", "MJCF file", "mjcf")
    big = tmp_path / "big.urdf"
    big.write_text("<robot name='b'><link name='a'/>" + "<!-- pad -->" * 200_000 + "</robot>")
    with limits.raised(description_mib=1):
        with pytest.raises(LimitError, match="more than the limit of 1 MiB"):
            prepare_description(big)


def test_urdfdom_error_lines_are_folded_into_the_one_error(tmp_path, capfd):
    """Two root links: urdfdom prints 'Error: ...' on the C++ stderr; it is now part of the
    FileFormatError and nothing reaches the process's stderr."""
    p = tmp_path / "two_roots.urdf"
    p.write_text('<robot name="t"><link name="a"/><link name="b"/></robot>')
    capfd.readouterr()
    with pytest.raises(FileFormatError) as ei:
        stiffopt.Robot.from_file(p, joint_compliance={"assume": 1e-4}, geometry=False)
    msg = _one_line(ei.value)
    assert capfd.readouterr().err == ""
    assert "could not be parsed" in msg and "native: Error" in msg and "root link" in msg


def test_every_refusal_is_a_stiffopt_error(tmp_path):
    for body in ("${1/0}", "${undefined_name}", "$(arg nope)", "${'a' + 1}", "${xacro.fatal('x')}",
                 "${xacro.load_yaml('missing.yaml')}", "${", "$(find nope)"):
        p = _xacro(tmp_path, f'<link name="{body}"/>\n')
        with pytest.raises(StiffoptError) as ei:
            expand_xacro(p, None, [])
        _one_line(ei.value)
    (tmp_path / "bad.yaml").write_text(f"a: [1, 2\nsecret: {SECRET}\n")
    p = _xacro(tmp_path, "<link name=\"${xacro.load_yaml('bad.yaml')}\"/>\n")
    with pytest.raises(FileFormatError) as ei:
        expand_xacro(p, None, [])
    assert "not valid YAML" in _one_line(ei.value) and SECRET not in str(ei.value)


def test_copied_ur_description_in_a_study_still_works(tmp_path):
    """The robot's files outside tests/data (a copied package) behave the same."""
    shutil.copytree(DATA / "ur_description", tmp_path / "ur_description")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        text = expand_xacro(tmp_path / "ur_description" / "urdf" / "ur5.xacro", None, [])
    ref = (REF / "ur5_default.urdf").read_text().replace("@DATA@", str(tmp_path.resolve()))
    assert text == ref
