"""Study figures: placement heat maps (thesis figure E.1), metric comparisons, the recommended
placement drawn with the robot.

Both take a :class:`stiffopt.study.StudyResults` and return a matplotlib ``Figure`` on an Agg
canvas (no pyplot state).
"""

from __future__ import annotations

import textwrap
from itertools import combinations

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle
from matplotlib.tri import Triangulation

from ..metrics import metric_unit

__all__ = ["placement_heatmap_figure", "metric_comparison_figure", "spearman_rho", "color_scale",
           "colormap_name", "view_axes", "recommended_pose_figure"]

BASE_RADIUS = 0.11  # m, drawn robot base (iiwa14 base ~0.22 m across)


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def spearman_rho(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation of two samples (NaN with fewer than 3 finite pairs): Pearson's
    correlation of the ranks, ties given their average rank (as ``scipy.stats.spearmanr``, without
    importing scipy.stats, which costs a report more than a second)."""
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.ptp(a[ok]) == 0 or np.ptp(b[ok]) == 0:
        return float("nan")
    ra, rb = _average_ranks(np.asarray(a)[ok]), _average_ranks(np.asarray(b)[ok])
    return float(np.corrcoef(ra, rb)[0, 1])


def _average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n of ``x``, tied values sharing their average rank."""
    _, inv, counts = np.unique(x, return_inverse=True, return_counts=True)
    upper = np.cumsum(counts)
    return (upper - (counts - 1) / 2.0)[inv.reshape(-1)]


def color_scale(values) -> tuple[str, float, float]:
    """The colour scale of a heat map (shared with the results viewer): ``("log", lo, hi)`` when
    the positive values span more than a factor 20, else ``("linear", lo, hi)``."""
    v = np.asarray(values, dtype=float)
    fin = v[np.isfinite(v)]
    if not fin.size:
        return "linear", 0.0, 1.0
    lo, hi = float(fin.min()), float(fin.max())
    if lo > 0 and hi / lo > 20:
        return "log", lo, hi
    return "linear", lo, hi if hi > lo else lo + 1e-12


def colormap_name(better: str) -> str:
    """``viridis`` with yellow = worst (reversed for higher-is-better metrics), figures and viewer."""
    return "viridis" if better == "lower" else "viridis_r"


def _norm(values):
    kind, lo, hi = color_scale(values)
    return LogNorm(lo, hi) if kind == "log" else Normalize(lo, hi)


def unit_label(name: str) -> str:
    """``[unit]`` of a metric for axis labels (``[dimensionless]`` when it has none)."""
    return f"[{metric_unit(name)}]"


_VIEWS = {(0, 1): "top view", (0, 2): "front view", (1, 2): "side view"}
_AXIS = "xyz"


def view_axes(xyz) -> tuple[int, int]:
    """The two base axes (indices) that spread the points ``xyz`` (N, 3) most: (0, 1) top view,
    (0, 2) front view (x, z), (1, 2) side view (y, z). A flat horizontal grid gives the top view."""
    P = np.asarray(xyz, float).reshape(-1, 3)
    spread = np.ptp(P, axis=0) if len(P) else np.zeros(3)
    if spread[2] <= 1e-9:
        return (0, 1)
    drop = int(np.argmin(spread))
    return tuple(a for a in range(3) if a != drop)  # type: ignore[return-value]


REASON_MARKERS = {"no IK solution": "x", "joint limit margin": "v", "singularity margin": "^",
                  "collision": "s", "stroke": "D"}


def _placement_reasons(res) -> dict[int, str]:
    """Per placement with an unreachable hole: the most frequent reason among its holes."""
    out: dict[int, str] = {}
    reasons = getattr(res, "reason", None) or [""] * res.n_targets
    for p in np.unique(res.placement):
        idx = np.flatnonzero((res.placement == p) & res.done & ~res.reached)
        if idx.size:
            rs = [reasons[t] or "unreachable" for t in idx]
            out[int(p)] = max(sorted(set(rs)), key=rs.count)
    return out


def requirement_level(res, metric: str) -> float | None:
    """The value where the requirement's verdict flips (1 for the tolerance metric, the required
    probability for ``probability_within``), None for metrics without a requirement."""
    if metric == "tolerance":
        return 1.0
    if metric == "probability_within":
        return float(res.config.get("required_probability", 0.95))
    return None


def placement_heatmap_figure(res, metric: str | None = None, *, aggregate: str | None = None,
                             table: tuple | None = None, which: str = "best",
                             recommended: int | None = -1) -> Figure:
    """Placement heat map, one panel per (target source, orientation), as thesis figure E.1.

    Each panel projects the placements onto the plane that spreads them (:func:`view_axes`: top,
    front or side view; m, base frame). Each placement is a square coloured by its aggregated
    metric (worst hole by default) of each hole's ``best`` (default) or ``worst`` configuration,
    on the scale of :func:`color_scale`; placements with an unreachable hole are grey markers, one
    marker per reason (the "unreachable because" layer). For metrics with a requirement the
    verdict boundary (m = 1, or P = the required level) is drawn as a red contour. The
    ``recommended`` placement (default: the study's recommendation; None: none) is a red star. The
    robot base is a grey circle at the origin, the table outline (config ``table``) a grey
    rectangle in the top view.
    """
    metric = metric or res.primary
    summ = res.placement_summaries(metric, aggregate, which)
    if recommended == -1:
        rec = res.recommended_placement()
        recommended = None if rec is None else rec.placement
    reasons = _placement_reasons(res)
    groups: dict[tuple[int, int], list] = {}
    for p in summ:
        groups.setdefault((p.source, p.orientation), []).append(p)
    keys = sorted(groups)
    k = max(len(keys), 1)
    ncol = min(k, 3)
    nrow = int(np.ceil(k / ncol))
    fig = _figure(3.8 * ncol + 1.0, 3.6 * nrow + 0.6)
    axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    vals = np.array([p.value for p in summ], dtype=float)
    norm = _norm(vals)
    better = res.metrics[metric].better
    cmap = colormap_name(better)
    tab = table
    if tab is None and res.config.get("table"):
        t = res.config["table"]
        tab = (tuple(t["xy_min"]), tuple(t["xy_max"]))
    level = requirement_level(res, metric)
    sc = None
    seen_reasons: set[str] = set()
    for ax, key in zip(axes, keys):
        ps = groups[key]
        P = np.array([p.xyz for p in ps]).reshape(-1, 3)
        i, j = view_axes(P)
        xy = P[:, [i, j]]
        v = np.array([p.value for p in ps])
        lo = np.minimum(xy.min(0), -BASE_RADIUS) - 0.12
        hi = np.maximum(xy.max(0), BASE_RADIUS) + 0.12
        if (i, j) == (0, 1) and tab is not None:
            ax.add_patch(Rectangle(tab[0], tab[1][0] - tab[0][0], tab[1][1] - tab[0][1], fill=False,
                                   ec="0.55", lw=1.5, zorder=1))
            lo, hi = np.minimum(lo, np.array(tab[0]) - 0.05), np.maximum(hi, np.array(tab[1]) + 0.05)
        ax.add_patch(Circle((0, 0), BASE_RADIUS, color="0.6", zorder=2))
        bad = ~np.isfinite(v)
        size = 60 if len(ps) < 60 else 25
        for r in sorted({reasons.get(p.placement, "unreachable") for p, b in zip(ps, bad) if b}):
            sel = np.array([b and reasons.get(p.placement, "unreachable") == r for p, b in zip(ps, bad)])
            ax.scatter(xy[sel, 0], xy[sel, 1], c="0.35", marker=REASON_MARKERS.get(r, "o"), s=size * 0.6,
                       zorder=3, label=r if r not in seen_reasons else None, gid=f"unreachable:{r}")
            seen_reasons.add(r)
        if (~bad).any():
            sc = ax.scatter(xy[~bad, 0], xy[~bad, 1], c=v[~bad], cmap=cmap, norm=norm, marker="s",
                            s=size, edgecolors="0.2", linewidths=0.4, zorder=4, gid="reachable")
        if level is not None and (~bad).sum() >= 3 and np.nanmin(v) < level < np.nanmax(v):
            try:
                tri = Triangulation(xy[~bad, 0], xy[~bad, 1])
                ax.tricontour(tri, v[~bad], levels=[level], colors="red", linewidths=1.2, zorder=5)
            except (ValueError, RuntimeError):  # collinear placements: no contour to draw
                pass
        if recommended is not None:
            sel = np.array([p.placement == recommended for p in ps])
            if sel.any():
                ax.scatter(xy[sel, 0], xy[sel, 1], marker="*", s=260, facecolors="none",
                           edgecolors="red", linewidths=1.6, zorder=6, label="recommended", gid="recommended")
        ax.set_aspect("equal")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_xlabel(f"{_AXIS[i]} [m] (base frame)")
        ax.set_ylabel(f"{_AXIS[j]} [m]")
        title = f"{ps[0].orientation_name}: {int(np.isfinite(v).sum())}/{len(ps)} reachable, {_VIEWS[(i, j)]}"
        ax.set_title("\n".join(textwrap.wrap(title, 44)), fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes[len(keys):]:
        ax.set_visible(False)
    agg = aggregate or res.config.get("aggregate", "worst")
    if sc is not None:
        cb = fig.colorbar(sc, ax=list(axes[:len(keys)]), shrink=0.85)
        cb.set_label(f"{metric} {unit_label(metric)}\n({'worst' if agg == 'worst' else 'mean'} hole, "
                     f"{which} configuration)", fontsize=8)
    handles, labels = [], []
    for ax in axes[:len(keys)]:
        h, lab = ax.get_legend_handles_labels()
        for hh, ll in zip(h, lab):
            if ll not in labels:
                handles.append(hh)
                labels.append(ll)
    if level is not None:
        handles.append(Line2D([], [], color="red", lw=1.2))
        labels.append(f"{'m = 1' if metric == 'tolerance' else f'P = {level:g}'} (requirement)")
    if handles:
        fig.legend(handles, [("unreachable: " + lab) if lab in seen_reasons else lab for lab in labels],
                   loc="outside lower center", ncol=min(len(handles), 3), fontsize=7, frameon=False)
    title = (f"{res.config.get('name', 'study')}: {which} {metric} per placement ({better} is better)")
    fig.suptitle("\n".join(textwrap.wrap(title, 40 * ncol)), fontsize=10)
    return fig


#: pairs of metrics whose rank correlation is at least this are not drawn (no information)
REDUNDANT_RHO = 0.995


def metric_comparison_figure(res, metrics: list[str] | None = None) -> Figure:
    """Scatter of every pair of metrics over the targets (each target's best value of each metric),
    Spearman's rho in each panel's title (thesis table 6.1 compares metrics by rank correlation)."""
    names = list(metrics or res.metric_names)
    allpairs = list(combinations(names, 2))
    rhos = {pq: spearman_rho(res.metrics[pq[0]].best, res.metrics[pq[1]].best) for pq in allpairs}
    dropped = [pq for pq in allpairs if np.isfinite(rhos[pq]) and abs(rhos[pq]) >= REDUNDANT_RHO]
    pairs = [pq for pq in allpairs if pq not in dropped][:6] or allpairs[:1] or [(names[0], names[0])]
    ncol = min(len(pairs), 3)
    nrow = int(np.ceil(len(pairs) / ncol))
    fig = _figure(3.4 * ncol, 3.1 * nrow)
    axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    for ax, (a, b) in zip(axes, pairs):
        va, vb = res.metrics[a].best, res.metrics[b].best
        ok = np.isfinite(va) & np.isfinite(vb)
        rho = spearman_rho(va, vb)
        ax.scatter(va[ok], vb[ok], s=8, alpha=0.7, c=res.orientation[ok], cmap="tab10", vmin=0, vmax=9)
        for name, setter in ((a, ax.set_xscale), (b, ax.set_yscale)):
            v = res.metrics[name].best
            v = v[np.isfinite(v)]
            if v.size and v.min() > 0 and v.max() / v.min() > 50:
                setter("log")
        ax.set_xlabel(f"{a} {unit_label(a)}", fontsize=8)
        ax.set_ylabel(f"{b} {unit_label(b)}", fontsize=8)
        ax.set_title(f"Spearman rho = {rho:.2f} (n = {int(ok.sum())})", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[len(pairs):]:
        ax.set_visible(False)
    names = {}
    for p in res.placements:
        names.setdefault(int(p["orientation"]), p["orientation_name"])
    if len(names) > 1:
        cmap = colormaps["tab10"]
        handles = [Line2D([], [], ls="", marker="o", ms=4, color=cmap(o / 9), label=n)
                   for o, n in sorted(names.items())]
        axes[0].legend(handles=handles, fontsize=7, loc="best")
    title = ("metric comparison over reachable targets (best value of each metric per target; "
             "colour = orientation)")
    if dropped:
        title += "; not drawn (same ranking, |rho| >= 0.995): " + ", ".join(
            f"{a} vs {b} (rho = {rhos[(a, b)]:.2f})" for a, b in dropped)
    fig.suptitle("\n".join(textwrap.wrap(title, 50 * ncol)), fontsize=9)
    return fig


def _box_corners(size, T) -> np.ndarray:
    """The 8 corners (8, 3) of a box of full extents ``size`` (m) at pose ``T`` (4, 4)."""
    h = np.asarray(size, float) / 2
    c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    return c @ np.asarray(T)[:3, :3].T + np.asarray(T)[:3, 3]


_EDGES = [(0, 1), (0, 2), (0, 4), (1, 3), (1, 5), (2, 3), (2, 6), (3, 7), (4, 5), (4, 6), (5, 7), (6, 7)]


def recommended_pose_figure(robot, q, boxes=(), targets=(), title: str = "") -> Figure:
    """The robot (links through the joint origins, base frame, m) in configuration ``q`` (n,) rad,
    with the cell's ``boxes`` ((name, size (3,), T_base_box (4, 4)) each: table, vice) and the
    ``targets`` (k, 3) hole entry points; front (x-z) and top (x-y) views side by side."""
    _, p = robot.joint_frames(np.asarray(q, float), check=False)
    P = np.vstack([np.zeros(3), p])
    tg = np.asarray(targets, float).reshape(-1, 3)
    fig = _figure(8.4, 4.0)
    axes = fig.subplots(1, 2)
    pts = [P, tg] + [_box_corners(s, T) for _, s, T in boxes]
    allp = np.vstack([x for x in pts if len(x)])
    for ax, (i, j), name in zip(axes, [(0, 2), (0, 1)], ["front view (x-z)", "top view (x-y)"]):
        for bname, size, T in boxes:
            C = _box_corners(size, T)
            for a, b in _EDGES:
                ax.plot(C[[a, b], i], C[[a, b], j], color="0.6", lw=0.8)
            ax.text(C[:, i].mean(), C[:, j].max(), str(bname or "box"), fontsize=6, color="0.4",
                    ha="center", va="bottom")
        ax.plot(P[:, i], P[:, j], "-o", color="tab:orange", lw=3, ms=4, label="robot (joint origins)")
        ax.plot(P[-1, i], P[-1, j], "k^", ms=6, label="TCP (drill tip)")
        if len(tg):
            ax.plot(tg[:, i], tg[:, j], "r.", ms=5, label="holes")
        ax.add_patch(Circle((0, 0), BASE_RADIUS, color="0.75", zorder=0))
        span = max(np.ptp(allp[:, i]), np.ptp(allp[:, j]), 0.3) / 2 + 0.1
        ci, cj = (allp[:, i].max() + allp[:, i].min()) / 2, (allp[:, j].max() + allp[:, j].min()) / 2
        ax.set_xlim(ci - span, ci + span)
        ax.set_ylim(cj - span, cj + span)
        ax.set_aspect("equal")
        ax.set_xlabel(f"{_AXIS[i]} [m] (base frame)")
        ax.set_ylabel(f"{_AXIS[j]} [m]")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    if title:
        fig.suptitle("\n".join(textwrap.wrap(title, 90)), fontsize=9)
    return fig
