"""Print stiffopt's public surface as JSON: ``python scripts/public_api.py > api.json``.

What a user's code, shell scripts and files touch: every public package's ``__all__`` (names and
kinds), every CLI command with its options, and the JSON schema of the task, path and study files.
Run it on two checkouts (``PYTHONPATH=<checkout>/src``) and diff the outputs to list API changes.
"""

from __future__ import annotations

import importlib
import inspect
import json
import sys

PACKAGES = ["stiffopt", "stiffopt.screw", "stiffopt.metrics", "stiffopt.process", "stiffopt.stiffness",
            "stiffopt.optimise", "stiffopt.path", "stiffopt.study", "stiffopt.identify", "stiffopt.gchisq",
            "stiffopt.kinematics", "stiffopt.gravity", "stiffopt.testing", "stiffopt.plugins",
            "stiffopt.figures", "stiffopt.viewer", "stiffopt.tolerances", "stiffopt.small_angle"]


def _kind(obj) -> str:
    if inspect.isclass(obj):
        return "class"
    if inspect.ismodule(obj):
        return "module"
    if callable(obj):
        try:
            return f"function{inspect.signature(obj)}"
        except (TypeError, ValueError):
            return "callable"
    return type(obj).__name__


def main() -> int:
    import warnings

    out: dict = {"packages": {}, "cli": {}, "schemas": {}}
    for name in PACKAGES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                mod = importlib.import_module(name)
            except ImportError as e:
                out["packages"][name] = f"not importable: {e}"
                continue
        names = getattr(mod, "__all__", None)
        out["packages"][name] = ({n: _kind(getattr(mod, n, None)) for n in sorted(names)}
                                 if names is not None else "no __all__")
    import typer

    from stiffopt.cli import app

    def walk(cmd, prefix):
        for sub_name, sub in sorted(getattr(cmd, "commands", {}).items()):
            walk(sub, f"{prefix} {sub_name}".strip())
        if not getattr(cmd, "commands", None):
            out["cli"][prefix] = sorted(o for p in cmd.params for o in (p.opts + p.secondary_opts))

    walk(typer.main.get_command(app), "")
    from stiffopt.config import TaskFileSpec
    from stiffopt.path.spec import PathFileSpec
    from stiffopt.study import config as study_config

    study = next(getattr(study_config, n) for n in ("StudyConfig", "StudySpec", "Study")
                 if hasattr(getattr(study_config, n, None), "model_json_schema"))
    for label, model in (("task file", TaskFileSpec), ("path file", PathFileSpec), ("study file", study)):
        out["schemas"][label] = model.model_json_schema()
    json.dump(out, sys.stdout, indent=1, sort_keys=True, default=str)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
