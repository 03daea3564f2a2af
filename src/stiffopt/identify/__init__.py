"""Identification and validation: joint compliances from measurements (thesis sections 5 and 6).

One module per concept:

* :mod:`~stiffopt.identify.joint_logs`: joint compliances from hand-loading logs (section 5.1,
  table 5.1); ``identify``, ``LoadLog``, ``read_log``, ``write_log``.
* :mod:`~stiffopt.identify.noise`: noise levels and the noise-bias correction of the log fit.
* :mod:`~stiffopt.identify.cartesian`: joint (tool, link) compliances from laser-tracker data.
* :mod:`~stiffopt.identify.least_squares`: the weighted least squares and identifiability rules.
* :mod:`~stiffopt.identify.design`: D-optimal tracker measurement plans.
* :mod:`~stiffopt.identify.tracker_data`: the tracker measurement file format.
* :mod:`~stiffopt.identify.synthetic_log`, :mod:`~stiffopt.identify.synthetic_tracker`: simulated
  inputs with a known compliance.
* :mod:`~stiffopt.identify.validation`: metric validation against measured performance (section 6,
  table 6.1).

``stiffopt.identify.identify`` and the log types stay importable from the package itself (they
were the module ``stiffopt.identify`` before it became this package).
"""

from __future__ import annotations

from .joint_logs import LoadLog, identify, loading_compliance, read_log, write_log

__all__ = ["LoadLog", "identify", "loading_compliance", "read_log", "write_log"]
