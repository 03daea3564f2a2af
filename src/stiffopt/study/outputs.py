"""The files a study writes into its results folder beside the store, and whether stiffopt may:
``results.csv`` (:mod:`stiffopt.study.export`), ``report/`` (:mod:`stiffopt.study.report`), and
the check made before a study computes anything (:func:`check_outputs`)."""

from __future__ import annotations

import os
import re
from pathlib import Path

from ..fileio import MANIFEST_NAME, adopt, check_may_write, refuse_symlink
from .store import STORE_NAME, _what_it_is

__all__ = ["CSV_NAME", "REPORT_DIR", "FIXED_NAMES", "check_outputs", "adopt_legacy"]

CSV_NAME = "results.csv"
REPORT_DIR = "report"

#: files of the report folder whose names do not depend on the results (checked before a study)
FIXED_NAMES = ("index.html", "summary.json", "recommended.json", "recommended.txt")


def check_outputs(out_dir: str | Path) -> None:
    """Refuse, before a study computes anything, ``results.csv`` or a report file in ``out_dir``
    that stiffopt did not write, or a link at ``report/`` (:func:`stiffopt.fileio.may_write`).

    Raises:
        OutputError: one line naming the file.
    """
    out = Path(out_dir)
    adopt_legacy(out)
    check_may_write(out / CSV_NAME)
    rep = out / REPORT_DIR
    refuse_symlink(rep, "report folder")
    if rep.is_dir():
        for name in FIXED_NAMES:
            check_may_write(rep / name)


def adopt_legacy(out_dir: str | Path) -> None:
    """A results folder written before manifests (a stiffopt store, no manifest): its
    ``results.csv`` and report files (the names stiffopt writes, regular files only) are
    recorded as stiffopt's, so that export and resume work as before."""
    out = Path(out_dir)
    store = out / STORE_NAME
    if os.path.lexists(out / MANIFEST_NAME) or not store.is_file() or store.is_symlink():
        return
    if _what_it_is(store) != "a stiffopt store":
        return
    top = [n for n in (STORE_NAME, STORE_NAME + ".lock", CSV_NAME)
           if (out / n).is_file() and not (out / n).is_symlink()]
    adopt(out, top)
    rep = out / REPORT_DIR
    if rep.is_dir() and not rep.is_symlink() and not os.path.lexists(rep / MANIFEST_NAME):
        ours = re.compile(r"(index\.html|summary\.json|recommended\.(json|txt)|heatmap_.+\.png|"
                          r"metric_comparison\.png|recommended_pose\.png)")
        adopt(rep, [p.name for p in rep.iterdir()
                    if ours.fullmatch(p.name) and p.is_file() and not p.is_symlink()])
