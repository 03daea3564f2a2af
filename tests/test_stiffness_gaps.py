"""Gaps of issue 13 items 1/3 closed by a1b: kernel warm-up and compile notice of the extended
kernels, the stiffness model named in outputs, ``--stiffness`` on compliance/evaluate, batched
element deflections, one-line errors for bad stiffness YAML."""

from __future__ import annotations

import types

import numpy as np
import pytest

import stiffopt
from stiffopt import _kernels, kinematics as kin
from stiffopt.stiffness import _extended_kernels


def test_warmup_includes_the_extended_kernels(monkeypatch):
    calls = []
    monkeypatch.setattr(_extended_kernels, "warmup", lambda: calls.append(1))
    names = []
    _kernels.warmup(progress=lambda i, total, name: names.append(name))
    if not _kernels.HAVE_NUMBA:
        pytest.skip("numba not available")
    assert calls == [1]
    assert "extended stiffness kernels" in names


@pytest.mark.skipif(not _kernels.HAVE_NUMBA, reason="numba not available")
def test_compile_notice_reports_the_extended_kernels(monkeypatch, capsys):
    from numba.core import event

    monkeypatch.setitem(_kernels._notice, "shown", False)
    monkeypatch.setitem(_kernels._notice, "compiled", [])
    listener = _kernels._CompileListener()
    for mod, name in ((_extended_kernels.__name__, "_tolerance_lanes"), (_extended_kernels.__name__, "_load"),
                      ("somebody.else", "_tolerance_lanes")):
        d = types.SimpleNamespace(py_func=types.SimpleNamespace(__qualname__=name, __module__=mod))
        listener.on_start(event.Event("numba:compile", event.EventStatus.START, data={"dispatcher": d}))
    assert _kernels._notice["compiled"] == ["_tolerance_lanes"]
    err = capsys.readouterr().err
    assert "compiling kernels, first run only" in err and "compiling _tolerance_lanes" in err
