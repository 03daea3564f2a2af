"""Run every benchmark in this folder, one after the other: ``python benchmarks/run_all.py [--quick]``.

Each benchmark prints per-stage costs next to a baseline timed in the same run, as ratios.
Extra arguments are passed to every benchmark that accepts them (whose source names the option,
e.g. ``--quick``), so that one benchmark's option does not make another one exit with a usage
error; ``bench_kinematics.py`` also measures 10^6 configurations unless ``--quick``.

Before and after in one run: ``python benchmarks/run_all.py --compare OLD_CHECKOUT [--quick]``
runs each benchmark of this checkout and the same-named benchmark of ``OLD_CHECKOUT`` (a git
worktree of an older commit; its own ``benchmarks/`` and ``src/``), alternating old and new per
benchmark, each with its checkout's ``src`` first on ``PYTHONPATH`` and its kernels compiled
beforehand (``stiffopt warmup``, untimed). It then pairs the lines of the two outputs and prints
every ratio figure (a number followed by ``x``: the speed-ups and ratios against the peer timed in
the same process) before and after, with the change in per cent; a ratio is dimensionless, so it
is the figure to compare across two runs on a shared machine, not the absolute times. Lines whose
figures moved by more than 5 % are marked ``*``: read the line to see which way is better (a
speed-up should not fall; a "stiffopt/peer" time ratio should not rise). ``bench_recommend.py``
takes the old checkout's ``src`` as its argument and is run only with ``--compare``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ORDER = ["bench_kinematics.py", "bench_stiffness.py", "bench_gchisq.py", "bench_optimise.py", "bench_study.py",
         "bench_path.py", "bench_gravity.py"]
#: benchmarks that compare two checkouts themselves: given the old ``src``, run only with --compare
NEEDS_OLD = {"bench_recommend.py"}
_RATIO = re.compile(r"(?<![\w.])(\d+(?:\.\d+)?)x\b")


def _accepted(script: Path, args: list[str]) -> list[str]:
    """The options of ``args`` (with their values) that ``script`` mentions in its source."""
    text = script.read_text()
    out: list[str] = []
    keep = False
    for a in args:
        if a.startswith("--"):
            keep = f'"{a.split("=")[0]}"' in text
        if keep:
            out.append(a)
    return out


def _scripts(folder: Path) -> list[Path]:
    scripts = [folder / s for s in ORDER if (folder / s).exists()]
    return scripts + sorted(p for p in folder.glob("bench_*.py") if p.name not in ORDER)


def _run(script: Path, src: Path, args: list[str], old_src: Path | None) -> tuple[int, str]:
    env = dict(os.environ, PYTHONPATH=str(src) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    extra = ["--million"] if script.name == "bench_kinematics.py" and "--quick" not in args else []
    pre = [str(old_src)] if script.name in NEEDS_OLD else []
    r = subprocess.run([sys.executable, str(script), *pre, *extra, *_accepted(script, args)],
                       env=env, capture_output=True, text=True, check=False)
    return r.returncode, r.stdout + (f"\n[stderr]\n{r.stderr}" if r.returncode else "")


def _label(line: str) -> str:
    """The line with every number as ``#``: the same stage in two runs has the same label."""
    return re.sub(r"\s+", " ", re.sub(r"\d[\d.,]*", "#", line)).strip()


def _compare(name: str, old: str, new: str) -> list[str]:
    """The ratio figures of ``old`` and ``new`` output, line by line (paired by label, in order)."""
    olds = [ln for ln in old.splitlines() if _RATIO.search(ln)]
    news = [ln for ln in new.splitlines() if _RATIO.search(ln)]
    out, j = [], 0
    for lo in olds:
        k = next((i for i in range(j, len(news)) if _label(news[i]) == _label(lo)), None)
        if k is None:
            out.append(f"  (not in the new output) {lo.strip()[:100]}")
            continue
        j = k + 1
        a = [float(v) for v in _RATIO.findall(lo)]
        b = [float(v) for v in _RATIO.findall(news[k])]
        if len(a) != len(b):
            out.append(f"  (figures differ) {lo.strip()[:100]}")
            continue
        ch = [(y / x - 1) * 100 if x else float("nan") for x, y in zip(a, b)]
        mark = "*" if any(abs(c) > 5 for c in ch) else " "
        figs = "  ".join(f"{x:g}x -> {y:g}x ({c:+.1f} %)" for x, y, c in zip(a, b, ch))
        out.append(f"{mark} {lo.strip()[:48]:<48s} {figs}")
    return [f"---- {name}: ratio figures, old -> new"] + out


def main() -> int:
    argv = sys.argv[1:]
    old_root = None
    if "--compare" in argv:
        i = argv.index("--compare")
        old_root = Path(argv[i + 1]).resolve()
        argv = argv[:i] + argv[i + 2:]
    new_src = HERE.parent / "src"
    failed = 0
    if old_root is None:
        for s in _scripts(HERE):
            if s.name in NEEDS_OLD:
                continue
            print(f"==== {s.name}", flush=True)
            extra = ["--million"] if s.name == "bench_kinematics.py" and "--quick" not in argv else []
            r = subprocess.run([sys.executable, str(s), *extra, *_accepted(s, argv)], check=False)
            failed += r.returncode != 0
        return 1 if failed else 0
    for src in (old_root / "src", new_src):  # compile both trees' kernels, untimed
        subprocess.run([sys.executable, "-c", "from stiffopt.cli import main; raise SystemExit(main(['warmup']))"],
                       env=dict(os.environ, PYTHONPATH=str(src)), capture_output=True, check=False)
    summary = []
    for s in _scripts(HERE):
        old_script = old_root / "benchmarks" / s.name
        if not old_script.exists():
            print(f"==== {s.name}: not in {old_root}, skipped", flush=True)
            continue
        print(f"==== {s.name} (old: {old_root.name})   load {os.getloadavg()[0]:.2f}", flush=True)
        rc_old, out_old = _run(old_script, old_root / "src", argv, old_root / "src")
        print(out_old, flush=True)
        print(f"==== {s.name} (new)   load {os.getloadavg()[0]:.2f}", flush=True)
        rc_new, out_new = _run(s, new_src, argv, old_root / "src")
        print(out_new, flush=True)
        failed += (rc_old != 0) + (rc_new != 0)
        if s.name not in NEEDS_OLD:
            summary += _compare(s.name, out_old, out_new)
    print("\n".join(["", "==== before (old) and after (new), ratio figures; * moved by more than 5 %"] + summary))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
