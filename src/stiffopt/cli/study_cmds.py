"""Study commands: ``stiffopt study CONFIG --out DIR``, ``stiffopt study-export DIR`` and
``stiffopt recommend DIR``."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..errors import InputError, StoreError, UnreachableError
from ..study import load_results, load_study, run_study, summary_table, write_csv, write_report
from ..fileio import json_dumps
from ..study.report import REPORT_DIR, _write, recommendation_text
from ..study.robust import parse_margin
from ..study.runner import recommend_results
from ..study.store import check_store
from ._app import app


def _finish(out: Path, console, wall: float | None = None, info=None) -> int:
    """Export CSV and report, print the summary; an all-unreachable study raises
    :class:`~stiffopt.errors.UnreachableError` (exit 2) after writing everything."""
    res = load_results(out)
    csv_path = write_csv(res)
    index = write_report(res)
    console.print(summary_table(res))
    summ = res.placement_summaries()
    console.print(f"placements: {sum(p.fully_reachable for p in summ)} of {len(summ)} fully reachable "
                  f"(every target of the placement)")
    rec = (index.parent / "recommended.txt").read_text().strip()
    console.print(rec, markup=False)  # plain text: "E[m^2]" is not a rich tag
    if res.unchecked_links:
        console.print(f"not checked for collisions (meshes not found): {', '.join(res.unchecked_links)}")
    if res.compliance_note:
        console.print(f"[bold]{res.compliance_note}[/bold]")
    sm = res.stiffness_model
    console.print(f"stiffness model {sm['model']}"
                  + (f" (parameters given, hash {sm['parameters_hash']})" if sm["parameters_given"] else " (no parameters)"))
    if res.seeding:
        s = json.loads((index.parent / "summary.json").read_text())["seeding"]
        console.print(f"neighbour seeding: {s['improved_targets']} of {s['processed']} re-optimised "
                      f"targets improved ({s['improved_over_1pct']} values by more than 1 %, "
                      f"{s['newly_reached']} newly reached; median {100 * s['median_relative_change']:.2f} %, "
                      f"max {100 * s['max_relative_change']:.2f} %)")
    console.print(f"results: {out / 'results.sqlite'}, {csv_path}, {index}")
    if info is not None and wall is not None:
        console.print(f"{info.computed} targets computed, {info.skipped} resumed from the store, "
                      f"backend {info.backend} x {info.workers}, wall time {wall:.1f} s")
        if info.recommendation is not None:
            console.print(f"recommendation stage: {info.extra.get('robust_elapsed', 0.0):.1f} s of it "
                          f"({info.recommendation.computed} hole re-optimisations computed: misplacement "
                          f"test, margin trade-off, placement refinement)")
    if res.done.all() and not res.reached.any():
        raise UnreachableError(f"no target of the study is reachable ({res.n_targets} targets); the "
                               f"store and the report are written ({index}); check the robot, tool "
                               f"and placements")
    return 0


@app.command("study")
def study_cmd(
    config: Annotated[Path, typer.Argument(help="Study YAML file.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Results folder (created).")],
    workers: Annotated[Optional[int], typer.Option(help="Worker processes (default: all cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option(
        help="Dask scheduler address (tcp://host:8786), or 'local' for a local Dask cluster.")] = None,
    new: Annotated[bool, typer.Option("--new", help="Discard an existing store in --out and start over "
                                                    "(never a file stiffopt did not write).")] = False,
    force: Annotated[bool, typer.Option("--force", help="Write into an existing --out that holds other "
                                                        "files (beside them; never over a file stiffopt "
                                                        "did not write).")] = False,
    seed: Annotated[Optional[int], typer.Option(help="Override the study seed.")] = None,
    progress: Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress bar.")] = True,
    force_workers: Annotated[bool, typer.Option(
        "--force-workers", help="Use --workers even above the core count (default: capped).")] = False,
    worker_timeout: Annotated[Optional[float], typer.Option(
        "--worker-timeout", metavar="SECONDS",
        help="Stop when no worker finishes a target for this long (finished targets are kept; "
             "the same command resumes); 0 waits forever. [default: 600]")] = None,
    connect_timeout: Annotated[Optional[float], typer.Option(
        "--connect-timeout", metavar="SECONDS",
        help="Time to reach the --scheduler (TCP connection and Dask handshake). [default: 10]")] = None,
) -> None:
    """Run (or resume) a workcell study: every target optimised, results in --out/results.sqlite,
    results.csv and report/index.html. Re-running the same command resumes an interrupted study."""
    from rich.console import Console

    console = Console()
    study = load_study(config)
    if seed is not None:
        study = study.with_seed(seed)
    t0 = time.perf_counter()
    try:
        info = run_study(study, out, workers=workers, scheduler=scheduler, new=new,
                         progress=Console(stderr=True) if progress else False,
                         force_workers=force_workers, force=force, worker_timeout=worker_timeout,
                         connect_timeout=connect_timeout)
    except KeyboardInterrupt:
        typer.echo(f"interrupted; finished targets are kept in {out / 'results.sqlite'}: run the "
                   f"same command again to resume", err=True)
        # SystemExit, not typer.Exit: with standalone_mode=False click returns an Exit's code
        # instead of raising it, and stiffopt.cli.main would report 0
        raise SystemExit(130) from None
    wall = time.perf_counter() - t0
    _finish(out, console, wall, info)


@app.command("study-export")
def study_export_cmd(
    out: Annotated[Path, typer.Argument(help="Results folder of a study.")],
) -> None:
    """Rewrite results.csv and report/ from a results folder (also for partial results)."""
    from rich.console import Console

    _finish(out, Console())


@app.command("study-check")
def study_check_cmd(
    out: Annotated[Path, typer.Argument(help="Results folder of a study (or its results.sqlite).")],
    repair: Annotated[bool, typer.Option("--repair", help="Salvage the intact rows into a new store "
                                                          "(the damaged one is kept as results.damaged.sqlite).")] = False,
) -> None:
    """Check a results store: SQLite's integrity check and every row's digest. With --repair, the
    intact rows go into a new store in its place; the lost targets are recomputed when the study
    is run again (same command)."""
    report = check_store(out, repair=repair)
    for line in report.lines():
        typer.echo(line)
    if not report.ok and not report.repaired:
        raise StoreError(f"the results store in {str(out)!r} is damaged ({len(report.problems)} "
                         f"problems); run 'stiffopt study-check {str(out)} --repair' to salvage the "
                         f"intact rows")


def parse_tolerance(text: str) -> dict:
    """``--placement-tolerance``: ``XYZ`` (m) or ``XYZ,RPY_DEG`` (m, deg)."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) not in (1, 2) or not all(0 <= v < float("inf") for v in vals):
        raise InputError(f"--placement-tolerance {str(text)[:60]!r}: give XYZ (m) or XYZ,RPY_DEG "
                         f"(m, deg), numbers >= 0, e.g. 0.005 or 0.005,1.0")
    if vals[0] > 0.5 or (len(vals) == 2 and vals[1] > 30):
        raise InputError(f"--placement-tolerance {str(text)[:60]!r}: at most 0.5 m and 30 deg")
    out = {"xyz": vals[0]}
    if len(vals) == 2:
        out["rpy_deg"] = vals[1]
    return out


@app.command("recommend")
def recommend_cmd(
    out: Annotated[Path, typer.Argument(help="Results folder of a study.")],
    placement_tolerance: Annotated[Optional[str], typer.Option(
        "--placement-tolerance", help="Misplacement half-widths per base axis: XYZ in m, or XYZ,RPY_DEG "
                                      "(default: the study's placement_tolerance).")] = None,
    margin: Annotated[Optional[list[str]], typer.Option(
        "--margin", help="NAME=VALUE replacing a search margin for the ranking (repeatable): "
                         "joint_limit=10deg, singularity=0.02, clearance=5mm; the holes are "
                         "re-optimised under it.")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print recommended.json instead of the summary.")] = False,
    workers: Annotated[Optional[int], typer.Option(help="Worker processes (default: all cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option(
        help="Dask scheduler address (tcp://host:8786), or 'local' for a local Dask cluster.")] = None,
) -> None:
    """Re-rank a study's placements from its store (misplacement test, margins), computing only
    the re-optimisations the store lacks; rewrites report/recommended.json and recommended.txt."""
    tol = parse_tolerance(placement_tolerance) if placement_tolerance is not None else None
    margins = dict(parse_margin(m) for m in margin) if margin else None
    t0 = time.perf_counter()
    rset = recommend_results(out, tolerance=tol, margins=margins, workers=workers, scheduler=scheduler)
    res = load_results(out)
    # the whole report follows the new ranking: index.html, recommended.json/txt, the recommended
    # placement's program in OUT/recommended/ (the ranking is read back from the store's cache)
    write_report(res)
    rep = Path(out) / REPORT_DIR
    rec = json.loads((rep / "recommended.json").read_text())
    rec["recommend_elapsed_s"] = time.perf_counter() - t0
    rec["recommend_computed"] = rset.computed
    text = json_dumps(rec, indent=2)
    _write(rep / "recommended.json", text)
    line = recommendation_text(rec)
    if json_out:
        typer.echo(text)
    else:
        typer.echo(line)
        typer.echo(f"why: {rec['why']}")
        typer.echo(f"{rset.computed} re-optimisations computed, the rest read from the store; "
                   f"{time.perf_counter() - t0:.1f} s")
