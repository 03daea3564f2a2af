"""The layering of the package, measured from the code (the AST of every module), not by eye.

Data flows one way: robot -> stiffness model -> process -> metric -> optimiser -> path -> study ->
store -> report/viewer. The core never imports the layers above it, figures never import the
study, and the module-level imports form no cycle (docs/dev/architecture.md).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "stiffopt"

#: the core: robot, kinematics, kernels, screw, geometry, errors, stiffness, process, metrics, gchisq, batch
CORE = ("robot", "kinematics", "_kernels", "screw", "geometry", "errors", "stiffness", "process",
        "metrics", "gchisq", "batch")
ABOVE_CORE = ("optimise", "path", "study", "viewer", "cli")


def _module_name(p: Path) -> str:
    rel = p.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(p: Path):
    """``(target module, top_level)`` of every stiffopt import in ``p`` (relative ones resolved)."""
    tree = ast.parse(p.read_text(), str(p))
    mod = _module_name(p)
    pkg = mod if p.name == "__init__.py" else mod.rsplit(".", 1)[0]
    top = {id(n) for n in tree.body}
    # imports under a module-level `if`/`try` (optional dependencies) are module level too;
    # those under `if TYPE_CHECKING:` are for annotations only and never run
    typing_only = set()
    for n in tree.body:
        if isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test):
            typing_only |= {id(m) for m in ast.walk(n)}
        elif isinstance(n, (ast.If, ast.Try)):
            top |= {id(m) for m in ast.walk(n) if isinstance(m, (ast.Import, ast.ImportFrom))}
    out = []
    for n in ast.walk(tree):
        if id(n) in typing_only:
            continue
        if isinstance(n, ast.ImportFrom):
            if n.level:
                base = pkg.split(".")
                base = base[: len(base) - (n.level - 1)]
                target = ".".join(base + ([n.module] if n.module else []))
            else:
                target = n.module or ""
            if target.startswith("stiffopt"):
                names = [target] if n.module else [f"{target}.{a.name}" for a in n.names]
                if n.module:  # `from .x import y`: y may itself be a submodule
                    names += [f"{target}.{a.name}" for a in n.names if (SRC.parent / f"{target}.{a.name}".replace(".", "/")).exists()
                              or (SRC.parent / (f"{target}.{a.name}".replace(".", "/") + ".py")).exists()]
                out += [(t, id(n) in top) for t in names]
        elif isinstance(n, ast.Import):
            out += [(a.name, id(n) in top) for a in n.names if a.name.startswith("stiffopt")]
    return out


def _modules():
    return sorted(SRC.rglob("*.py"))


def _layer(mod: str) -> str:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_core_never_imports_the_layers_above_it():
    bad = []
    for p in _modules():
        mod = _module_name(p)
        if _layer(mod) not in CORE:
            continue
        for target, _ in _imports(p):
            if _layer(target) in ABOVE_CORE:
                bad.append(f"{mod} imports {target}")
    assert not bad, bad


def test_figures_never_import_the_study():
    bad = [f"{_module_name(p)} imports {t}" for p in _modules() if _layer(_module_name(p)) == "figures"
           for t, _ in _imports(p) if _layer(t) == "study"]
    assert not bad, bad


def _graph():
    mods = {_module_name(p): p for p in _modules()}
    g = {}
    for m, p in mods.items():
        deps = set()
        for t, top in _imports(p):
            if not top:
                continue
            while t and t not in mods:  # `from stiffopt.x import name`: the module x
                t = t.rsplit(".", 1)[0] if "." in t else ""
            if t and t != m:
                deps.add(t)
        g[m] = deps
    return g


def _cycles(g):
    index, low, stack, on, out, i = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = i[0]
        i[0] += 1
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def _is_package_reexport_cycle(comp, g):
    """A package ``__init__`` that re-exports its submodules, which import siblings through the
    package, is Python's normal shape, not a cycle between concepts: allowed when every member is
    the package or one of its direct submodules."""
    pkgs = {m for m in comp if (SRC.parent / m.replace(".", "/") / "__init__.py").exists()}
    return len(pkgs) == 1 and all(m == next(iter(pkgs)) or m.rsplit(".", 1)[0] == next(iter(pkgs)) for m in comp)


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_level_import_cycle():
    g = _graph()
    cycles = [c for c in _cycles(g) if not _is_package_reexport_cycle(c, g)]
    assert not cycles, cycles


def function_local_imports() -> int:
    """The number of imports of stiffopt modules made inside functions."""
    return sum(1 for p in _modules() for _, top in _imports(p) if not top)


def test_at_most_100_function_local_imports_of_stiffopt_modules():
    assert function_local_imports() <= 100


def _model_class_tests(text: str, where: str = "") -> list[str]:
    """``x is VJM`` / ``isinstance(x, ExtendedVJM)`` / ``type(x) in (...)`` tests of a concrete
    stiffness model class in the module source ``text``."""
    names = {"VJM", "ExtendedVJM"}

    def used(node) -> set[str]:
        return {m.id for m in ast.walk(node) if isinstance(m, ast.Name)} | {
            m.attr for m in ast.walk(node) if isinstance(m, ast.Attribute)}

    out = []
    for n in ast.walk(ast.parse(text)):
        if isinstance(n, ast.Compare) and any(isinstance(op, (ast.Is, ast.IsNot, ast.In, ast.NotIn, ast.Eq))
                                              for op in n.ops):
            hit = used(n) & names
        elif isinstance(n, ast.Call) and getattr(n.func, "id", "") in ("isinstance", "issubclass") and len(n.args) > 1:
            hit = used(n.args[1]) & names
        else:
            continue
        if hit:
            out.append(f"{where}:{n.lineno}")
    return out


def test_no_test_of_a_concrete_model_class_outside_stiffness():
    bad = [hit for p in _modules() if _layer(_module_name(p)) != "stiffness"
           for hit in _model_class_tests(p.read_text(), str(p.relative_to(SRC)))]
    assert not bad, bad


def test_the_model_class_test_finder_finds_one():
    text = "def f(model):\n    return type(model) is VJM or isinstance(model, (ExtendedVJM, int))\n"
    assert _model_class_tests(text) == [":2", ":2"]
    assert _model_class_tests("def f(model):\n    return model.linear\n") == []


def _ruff():
    import shutil
    import sys

    exe = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    return exe if Path(exe).exists() else None


def test_imports_at_the_top_except_in_the_listed_files():
    """ruff's import-outside-top-level rule (PLC0415) with the per-file exceptions of
    pyproject.toml (regenerated by scripts/ruff_local_imports.py): a file not listed there imports
    nothing inside a function."""
    import subprocess

    exe = _ruff()
    if exe is None:
        pytest.skip("ruff is not installed (pip install ruff; it is in the test extra)")
    root = SRC.parents[1]
    r = subprocess.run([exe, "check", "--no-cache", "--select", "PLC0415", "--output-format", "concise", "src"],
                       cwd=root, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:] + (
        "\nmove these imports to the top of the file, or (heavy optional dependencies only) run "
        "python scripts/ruff_local_imports.py")
