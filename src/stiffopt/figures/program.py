"""Figures of a drilling program (the study report's recommended placement): the joint angles
against time along the whole motion, and the metric per hole next to its references. Pure: data
in, a matplotlib Figure out."""

from __future__ import annotations

import numpy as np

from ._common import new_figure

__all__ = ["program_joints_figure", "hole_metric_figure"]


def program_joints_figure(times, q, joint_names, hole, phase, lower=None, upper=None, *, title: str = ""):
    """Joint angles (deg) against ``time_from_start`` (s) of every trajectory point.

    Args:
        times: (P,) s; q: (P, n) rad; joint_names: n names; hole: (P,) hole index of each point;
        phase: (P,) ``approach``/``feed``/``retract``; lower, upper: (n,) joint limits, rad
        (drawn as dotted lines in each joint's colour when given).
    """
    t = np.asarray(times, float)
    Q = np.degrees(np.asarray(q, float))
    hole = np.asarray(hole)
    fig = new_figure(7.5, 3.8)
    ax = fig.add_subplot()
    colours = [f"C{j % 10}" for j in range(Q.shape[1])]
    for j, nm in enumerate(joint_names):
        ax.plot(t, Q[:, j], color=colours[j], lw=1.2, label=nm)
    feed = np.asarray([p == "feed" for p in phase])
    for h in np.unique(hole):
        k = np.flatnonzero((hole == h) & feed)
        if k.size:
            ax.axvspan(t[k[0]], t[k[-1]], color="0.85", lw=0, zorder=0)
            ax.text(0.5 * (t[k[0]] + t[k[-1]]), 0.98, f"hole {int(h)}", transform=ax.get_xaxis_transform(),
                    ha="center", va="top", fontsize=7)
    if lower is not None and upper is not None:
        lo, hi = np.degrees(np.asarray(lower, float)), np.degrees(np.asarray(upper, float))
        span = (np.nanmin(Q), np.nanmax(Q))
        for j in range(Q.shape[1]):
            for v in (lo[j], hi[j]):
                if span[0] - 20 <= v <= span[1] + 20:  # only limits near the motion
                    ax.axhline(v, color=colours[j], lw=0.7, ls=":")
    ax.set_xlabel("time from start [s]")
    ax.set_ylabel("joint angle [deg]")
    ax.set_title(title or "joint angles along the program", loc="left")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0),
              title="grey: feed\ndotted: limits", title_fontsize=7)
    return fig


def hole_metric_figure(holes, program, study_best, naive=None, *, metric: str = "tolerance", limit: float | None = 1.0,
                       title: str = ""):
    """Per hole: the metric of the program's configuration, of the hole's own study optimum and
    (optional) of the naive configuration; ``limit``: the requirement (m <= 1) as a line."""
    h = np.asarray(holes, int)
    x = np.arange(h.size)
    fig = new_figure(7.0, 3.2)
    ax = fig.add_subplot()
    series = [("program (one continuous motion)", program, "C0")]
    if study_best is not None and all(v is not None for v in study_best):
        series.append(("study optimum of the hole alone", study_best, "C2"))
    if naive is not None:
        series.append(("naive (IK nearest home)", naive, "C3"))
    w = 0.8 / len(series)
    for k, (label, v, c) in enumerate(series):
        vals = np.array([np.nan if a is None else a for a in v], float)
        ax.bar(x + (k - (len(series) - 1) / 2) * w, vals, w, label=label, color=c)
    if limit is not None:
        ax.axhline(limit, color="k", lw=0.8, ls="--", label=f"requirement ({metric} <= {limit:g})")
    ax.set_xticks(x, [f"hole {int(v)}" for v in h])
    ax.set_ylabel(f"{metric} (worst along the feed)")
    if naive is not None and np.nanmax(np.array([np.nan if a is None else a for a in naive], float)) > 20 * max(
            np.nanmax(np.array([np.nan if a is None else a for a in program], float)), 1e-12):
        ax.set_yscale("log")
    ax.set_title(title or f"{metric} per hole", loc="left")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig
