"""Joint-compliance identification from loading logs (thesis section 5).

A log records a robot in joint position control while loads are applied by hand (section 5.1):
``time`` (s) and, for each joint j = 1..n, ``q_cmd_j``, ``q_msr_j`` (rad) and ``tau_ext_j`` (N m).
The position error is ``e = q_msr - q_cmd``. The pipeline per joint is:

1. Gravity/offset removal: the rest level of the torque is taken as zero (section 5.1). The thesis
   used the first readings; here the rest samples are the *quiet stretches wherever they are*
   (start, between loads, end; :func:`stiffopt.identify.noise.rest_level`), so a log that starts
   or ends under load works. Less than ``rest_time`` seconds of rest in total is flagged.
2. Loading phases: a light moving average of the torque is split into loads wherever it rises
   above an activity threshold (``noise_sigmas`` times the rest-window noise, and at least
   ``activity_fraction`` of the torque limit or of the largest load); each load's loading phase runs
   from its start to its torque peak, in one direction (the sign of the peak).
3. Loading points: samples of a loading phase with torque in the loading direction and at least
   ``point_fraction`` of that load's peak (low-torque samples are dominated by sensor noise and by
   what the previous load left behind, section 5.3).
4. Loading compliance (section 5.4): the slope ``c`` of the line through the origin with
   ``fraction`` (default 90 %) of the loading points below it, i.e. the ``fraction`` quantile of
   ``e / tau`` over the loading points of both directions pooled.
5. Noise-corrected loading compliance: the same line corrected for the upward bias that sensor
   noise gives it (SIMEX with the noise levels measured on the rest stretches,
   :func:`stiffopt.identify.noise.simex_loading_compliance`); reported next to the thesis' value with
   the estimated bias. The thesis' value stays the default written to files.

Each joint's result carries table 5.1's columns (maximum torque seen, minimum stiffness ``1/c``,
maximum compliance ``c``), the cycles and points used, and quality flags (:data:`FLAGS`). A joint
that was never loaded gets ``compliance = nan`` and the flag ``not_loaded``; it is never given a
number silently.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import FileFormatError, InputError, ShapeError, check_name
from ..fileio import check_input_file, ensure_dir, os_reason, replacing, save_figure
from ..robot import write_compliance_file
from .noise import difference_sigma, loading_compliance, rest_level, simex_loading_compliance

__all__ = [
    "LoadLog",
    "LoadingPhase",
    "JointIdentification",
    "IdentificationResult",
    "FLAGS",
    "read_log",
    "write_log",
    "identify",
    "loading_phases",
    "loading_compliance",
    "plot_identification",
]

Array = NDArray[np.float64]

#: Quality flags a joint result may carry, with their meaning.
FLAGS = {
    "not_loaded": "no loading phase found: the joint was never loaded above the noise (no compliance)",
    "low_torque": "maximum torque seen is below min_torque_ratio (20 %) of the joint's torque limit",
    "few_cycles": "fewer loading cycles than min_cycles",
    "one_direction": "loaded in one direction only (the thesis loaded both directions)",
    "few_points": "fewer loading points than min_points",
    "non_positive": "compliance <= 0: the error does not follow the torque (sign convention?)",
    "not_at_rest": "less than rest_time seconds of rest (quiet at the rest level) in the whole log: the torque "
                   "offset may be wrong (no rest at all: no compliance)",
    "nan_dropped": "samples with NaN were dropped (nan='drop')",
}

_COL = re.compile(r"^(q_cmd|q_msr|tau_ext)_(\d+)$")

#: Estimators of the loading compliance: the thesis' 90 %-line and its noise-corrected version.
Estimator = Literal["thesis", "noise_corrected"]


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


# ---------------------------------------------------------------------------------------- log I/O
@dataclass(frozen=True)
class LoadLog:
    """A joint loading log.

    Attributes:
        time: (N,) s, strictly increasing.
        q_cmd: (N, n) commanded joint positions, rad.
        q_msr: (N, n) measured joint positions, rad.
        tau_ext: (N, n) external joint torques as logged (offset not removed), N m.
        source: where it came from (file name), for messages.
    """

    time: Array
    q_cmd: Array
    q_msr: Array
    tau_ext: Array
    source: str = "log"

    @classmethod
    def from_arrays(cls, time: ArrayLike, q_cmd: ArrayLike, q_msr: ArrayLike, tau_ext: ArrayLike,
                    source: str = "log") -> "LoadLog":
        """Validate shapes and time; NaN is allowed here (see ``nan`` in :func:`identify`)."""
        t = np.asarray(time, dtype=float)
        arrs = [np.asarray(a, dtype=float) for a in (q_cmd, q_msr, tau_ext)]
        arrs = [a.reshape(a.size, 1) if a.ndim == 1 else a for a in arrs]
        if t.ndim != 1:
            raise ShapeError(f"{source}: time must have shape (N,), got {t.shape}")
        for name, a in zip(("q_cmd", "q_msr", "tau_ext"), arrs):
            if a.ndim != 2 or a.shape[0] != t.size:
                raise ShapeError(f"{source}: {name} must have shape ({t.size}, n), got {a.shape}")
        if not (arrs[0].shape == arrs[1].shape == arrs[2].shape):
            raise ShapeError(f"{source}: q_cmd, q_msr and tau_ext shapes differ: "
                             f"{arrs[0].shape}, {arrs[1].shape}, {arrs[2].shape}")
        if t.size < 10:
            raise InputError(f"{source}: {t.size} samples; need at least 10 (a rest period and loads)")
        if not np.all(np.isfinite(t)):
            k = int(np.argmax(~np.isfinite(t)))
            raise InputError(f"{source}: time is NaN or inf at sample {k}")
        n = arrs[0].shape[1]
        check_bounds(source, ["time"], t[:, None], ["time"], "sample")
        for prefix, kind, a in (("q_cmd", "joint angle", arrs[0]), ("q_msr", "joint angle", arrs[1]),
                                ("tau_ext", "torque", arrs[2])):
            check_bounds(source, [f"{prefix}_{j}" for j in range(1, n + 1)], a, [kind] * n, "sample")
        dt = np.diff(t)
        if np.any(dt <= 0):
            k = int(np.argmax(dt <= 0)) + 1
            raise InputError(f"{source}: time is not strictly increasing at sample {k} "
                             f"(t = {t[k]:.6g} s after {t[k - 1]:.6g} s)")
        return cls(t, arrs[0], arrs[1], arrs[2], source)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q_cmd.shape[1]

    @property
    def error(self) -> Array:
        """Position error ``q_msr - q_cmd``, (N, n) rad."""
        return self.q_msr - self.q_cmd


def _columns_for(n: int) -> list[str]:
    cols = ["time"]
    for j in range(1, n + 1):
        cols += [f"q_cmd_{j}", f"q_msr_{j}", f"tau_ext_{j}"]
    return cols


def _table_from_columns(names: list[str], data: Array, source: str, n: int | None) -> LoadLog:
    idx = {c: i for i, c in enumerate(names)}
    joints = sorted({int(m.group(2)) for c in names if (m := _COL.match(c))})
    if 0 in joints:
        raise FileFormatError(f"{source}: joint columns are numbered j = 1..n, found "
                              f"{next(c for c in names if c.endswith('_0') and _COL.match(c))}")
    if n is None:
        n = max(joints) if joints else 0
    if n == 0:
        raise FileFormatError(
            f"{source}: no joint columns; need time and q_cmd_j, q_msr_j, tau_ext_j for j = 1..n "
            f"(columns found: {', '.join(names[:12])}{', ...' if len(names) > 12 else ''})"
        )
    missing = [c for c in _columns_for(n) if c not in idx]
    if missing:
        shown = ", ".join(missing[:8]) + (", ..." if len(missing) > 8 else "")
        raise FileFormatError(f"{source}: missing column(s) {shown} (need time and q_cmd_j, q_msr_j, "
                              f"tau_ext_j for j = 1..{n})")
    extra = [j for j in joints if j > n]
    if extra:
        raise InputError(f"{source}: has columns for joint {extra[0]} but the robot has {n} joints")
    col = lambda c: data[:, idx[c]]  # noqa: E731
    t = col("time")
    q_cmd = np.column_stack([col(f"q_cmd_{j}") for j in range(1, n + 1)])
    q_msr = np.column_stack([col(f"q_msr_{j}") for j in range(1, n + 1)])
    tau = np.column_stack([col(f"tau_ext_{j}") for j in range(1, n + 1)])
    return LoadLog.from_arrays(t, q_cmd, q_msr, tau, source=source)


#: sanity bounds of measured quantities, (largest magnitude, unit): a value beyond one is a unit
#: mistake or a damaged file, and its square (the least-squares fits) would overflow
BOUNDS = {"time": (1e10, "s"), "joint angle": (100.0, "rad"), "torque": (1e6, "N m"),
          "force": (1e6, "N"), "moment": (1e6, "N m"), "displacement": (1.0, "m"),
          "rotation": (math.pi, "rad"), "value": (1e300, "")}


def check_bounds(source: str, names: Sequence[str], data: Array, kinds: Sequence[str],
                 row: str = "row") -> None:
    """Refuse values beyond :data:`BOUNDS` (NaN passes: missing samples are handled elsewhere).

    Args:
        source: file name for the message; names: (k,) column names; data: (N, k);
        kinds: (k,) keys of :data:`BOUNDS`; row: what a row is called (``"row"``, ``"sample"``).

    Raises:
        InputError: one line naming the column, the row (1-based) and the value.
    """
    data = np.asarray(data, dtype=float).reshape(len(data), -1)
    with np.errstate(invalid="ignore"):
        for k, (name, kind) in enumerate(zip(names, kinds)):
            lim, unit = BOUNDS[kind]
            col = data[:, k]
            bad = np.flatnonzero(np.abs(col) > lim)  # NaN compares False; inf is caught
            if bad.size:
                i = int(bad[0])
                u = f" {unit}" if unit else ""
                raise InputError(f"{source}: column {name!r} {row} {i + 1} = {col[i]:.6g}{u} is beyond "
                                 f"+-{lim:g}{u} (no {kind} is that large: a unit mistake or a damaged "
                                 f"file?)")


#: limits of the CSV reader: the longest field (characters) and the number of columns
MAX_CSV_FIELD = 1 << 20
MAX_CSV_COLUMNS = 1_000_000


def _csv_rows(p: Path):
    """Stream ``(file line number, row)`` of the non-blank, non-comment rows of a CSV file, with
    one-line errors (an unterminated quote, a field over :data:`MAX_CSV_FIELD` characters, not
    UTF-8). The file is read line by line, never whole."""
    check_input_file(p, "file")
    line_no = 0

    def lines(fh):
        nonlocal line_no
        for ln in fh:
            line_no += 1
            if ln.strip() and not ln.lstrip().startswith("#"):
                yield ln

    old_limit = csv.field_size_limit()
    csv.field_size_limit(MAX_CSV_FIELD)
    try:
        with open(p, encoding="utf-8-sig", newline="") as fh:
            reader = csv.reader(lines(fh))
            while True:
                try:
                    row = next(reader)
                except StopIteration:
                    return
                except csv.Error as exc:
                    msg = str(exc)
                    if "field larger" in msg:
                        msg = f"a field longer than {MAX_CSV_FIELD} characters"
                    raise FileFormatError(f"{p.name}: line {line_no}: {msg}") from None
                yield line_no, row
    except UnicodeDecodeError:
        raise FileFormatError(f"{p.name}: not a text CSV file (not UTF-8, near line {line_no + 1})") from None
    except OSError as exc:
        raise FileFormatError(f"{p.name}: cannot be read: {os_reason(exc)}") from None
    finally:
        csv.field_size_limit(old_limit)


def _header(p: Path, rows) -> list[str]:
    try:
        _, first = next(rows)
    except StopIteration:
        raise FileFormatError(f"{p.name}: empty file (need a header row and data rows)") from None
    header = [h.strip() for h in first]
    if len(header) > MAX_CSV_COLUMNS:
        raise FileFormatError(f"{p.name}: {len(header)} columns, more than the limit of {MAX_CSV_COLUMNS}")

    for k, h in enumerate(header):  # names reach tables and messages: printable ones only
        if not h.isprintable():
            try:
                check_name(h, f"column {k + 1} name")
            except InputError as exc:
                raise FileFormatError(f"{p.name}: {exc}") from None
    seen: set[str] = set()
    dup: set[str] = set()
    for h in header:  # O(n)
        (dup if h in seen else seen).add(h)
    if dup:
        shown = sorted(dup)
        raise FileFormatError(f"{p.name}: duplicate column(s) {', '.join(shown[:8])}"
                              f"{', ...' if len(shown) > 8 else ''}")
    return header


def _unterminated(p: Path, line: int, row: list[str], width: int) -> None:
    if any("\n" in c for c in row):
        raise FileFormatError(f"{p.name}: line {line}: unterminated quoted field (a '\"' without its "
                              f"closing '\"')")


def read_table(path: str | Path) -> tuple[list[str], list[list[str]]]:
    """Read a CSV file: (header names, rows of strings). Lines starting with ``#`` are skipped.

    The file is streamed; the header check is O(columns).

    Raises:
        FileFormatError: missing, a folder/FIFO/device, empty, duplicate columns, a row with
            another field count, an unterminated quote, a field over :data:`MAX_CSV_FIELD`.
    """
    p = Path(path)
    rows = _csv_rows(p)
    header = _header(p, rows)
    body = []
    for k, (line, r) in enumerate(rows):
        if len(r) != len(header):
            _unterminated(p, line, r, len(header))
            raise FileFormatError(f"{p.name}: data row {k + 1} has {len(r)} fields, header has {len(header)}")
        body.append(r)
    return header, body


def _read_numeric(p: Path, wanted: Sequence[str] | None = None) -> tuple[list[str], Array]:
    """Stream the numeric columns ``wanted`` (default all) of a CSV file into one float array
    (rows, columns); empty cells are NaN. Peak memory is about the array plus one row (the file is
    never held whole), i.e. at most about the file size."""
    import array

    rows = _csv_rows(p)
    header = _header(p, rows)
    names = list(header) if wanted is None else [c for c in header if c in set(wanted)]
    index = {c: i for i, c in enumerate(header)}
    use = [index[c] for c in names]
    width = len(header)
    buf = array.array("d")
    nan = math.nan
    k = 0
    for k, (line, r) in enumerate(rows, start=1):
        if len(r) != width:
            _unterminated(p, line, r, width)
            raise FileFormatError(f"{p.name}: data row {k} has {len(r)} fields, header has {width}")
        try:
            buf.extend([float(r[i]) for i in use])
        except ValueError:
            vals = []
            for i in use:
                c = r[i]
                if not c.strip():
                    vals.append(nan)
                    continue
                try:
                    vals.append(float(c))
                except ValueError:
                    if "\n" in c:
                        _unterminated(p, line, r, width)
                    shown = repr(c) if len(c) <= 40 else repr(c[:37]) + "..."
                    raise FileFormatError(f"{p.name}: column {header[i]!r} row {k} is not a number: "
                                          f"{shown}") from None
            buf.extend(vals)
    data = np.frombuffer(buf, dtype=float).reshape(-1, len(use)) if use else np.zeros((k, 0))
    return names, data


def _to_float(header: list[str], body: list[list[str]], source: str, columns: Sequence[str] | None = None
              ) -> Array:
    use = list(range(len(header))) if columns is None else [header.index(c) for c in columns]
    try:
        return np.array([[float(r[i]) if r[i].strip() else math.nan for i in use] for r in body],
                        dtype=float).reshape(len(body), len(use))
    except ValueError:
        for k, r in enumerate(body):
            for i in use:
                try:
                    float(r[i]) if r[i].strip() else None
                except ValueError:
                    raise FileFormatError(f"{source}: column {header[i]!r} row {k + 1} is not a number: "
                                          f"{r[i]!r}") from None
        raise


def read_log(path: str | Path, n: int | None = None) -> LoadLog:
    """Read a loading log (CSV, or Parquet when pyarrow is installed).

    Args:
        path: file with columns ``time`` and ``q_cmd_j``, ``q_msr_j``, ``tau_ext_j`` (j = 1..n).
        n: expected number of joints (default: inferred from the column names).

    Raises:
        FileFormatError: missing file, missing columns (named), non-numeric cells.
        InputError: fewer than 10 samples, time not strictly increasing.
    """
    p = Path(path)
    if p.suffix.lower() in (".parquet", ".pq"):
        try:
            import pyarrow.parquet as pq
        except ImportError:
            raise FileFormatError(f"{p.name}: reading Parquet needs pyarrow (not installed); use CSV") from None
        if not p.is_file():
            raise FileFormatError(f"file {str(p)!r} does not exist")
        tab = pq.read_table(p)
        names = list(tab.column_names)
        data = np.column_stack([np.asarray(tab.column(c).to_numpy(), dtype=float) for c in names])
        return _table_from_columns(names, data, p.name, n)
    rows = _csv_rows(p)
    header = _header(p, rows)
    rows.close()
    if "time" not in header:
        raise FileFormatError(f"{p.name}: missing column time (need time and q_cmd_j, q_msr_j, tau_ext_j)")
    wanted = [c for c in header if c == "time" or _COL.match(c)]
    names, data = _read_numeric(p, wanted)  # streamed: memory about the numbers, not the text
    return _table_from_columns(names, data, p.name, n)


def write_log(path: str | Path, log: LoadLog) -> None:
    """Write a log as CSV in the :func:`read_log` format."""
    cols = _columns_for(log.n)
    data = np.empty((log.time.size, len(cols)))
    data[:, 0] = log.time
    data[:, 1::3] = log.q_cmd
    data[:, 2::3] = log.q_msr
    data[:, 3::3] = log.tau_ext

    with replacing(path, "w") as fh:  # atomic; a link at the name is replaced, never followed
        np.savetxt(fh, data, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")


# ---------------------------------------------------------------------------------------- analysis
@dataclass(frozen=True)
class LoadingPhase:
    """One load of one joint: samples ``start..peak`` rise, ``end`` is where the load is gone.

    Attributes:
        direction: +1 or -1, the sign of the peak torque.
        start, peak, end: sample indices (``end`` exclusive) into the (NaN-free) joint signal.
        peak_torque: signed peak torque (smoothed, offset removed), N m.
        points: (k,) sample indices of the loading points used for the compliance.
    """

    direction: int
    start: int
    peak: int
    end: int
    peak_torque: float
    points: NDArray[np.int64]


@dataclass(frozen=True)
class JointIdentification:
    """Identification result of one joint (a row of thesis table 5.1 plus diagnostics).

    Attributes:
        index: 0-based joint index; name: joint name (``joint_<j>`` without a robot).
        compliance: loading compliance, rad/(N m); ``nan`` when ``not_loaded``.
        max_torque: largest |torque| seen (offset removed, lightly smoothed), N m.
        torque_limit: the joint's torque limit, N m, or None when unknown.
        torque_offset: the rest torque removed (gravity), N m.
        cycles: loading cycles used; cycles_positive / cycles_negative by direction.
        points: loading points used.
        flags: quality flags (keys of :data:`FLAGS`).
        phases: the loading phases found.
        time, error, torque: the joint's (NaN-free) signals, s, rad, N m (offset removed).
        compliance_noise_corrected: the noise-corrected loading compliance (SIMEX), rad/(N m).
        noise_bias: estimated noise bias of ``compliance`` (``compliance - compliance_noise_corrected``).
        sigma_torque, sigma_error: noise levels measured on the rest stretches, N m and rad.
        rest_time: total rest time found, s; rest_stretches: how many separate rest stretches.
        starts_loaded, ends_loaded: the log starts / ends with this joint under load.
    """

    index: int
    name: str
    compliance: float
    max_torque: float
    torque_limit: float | None
    torque_offset: float
    cycles: int
    cycles_positive: int
    cycles_negative: int
    points: int
    flags: tuple[str, ...]
    phases: tuple[LoadingPhase, ...] = field(repr=False)
    time: Array = field(repr=False)
    error: Array = field(repr=False)
    torque: Array = field(repr=False)
    compliance_noise_corrected: float = math.nan
    noise_bias: float = math.nan
    sigma_torque: float = math.nan
    sigma_error: float = math.nan
    rest_time: float = math.nan
    rest_stretches: int = 0
    starts_loaded: bool = False
    ends_loaded: bool = False

    @property
    def stiffness(self) -> float:
        """Minimum stiffness ``1 / compliance``, N m/rad (nan if not identified)."""
        c = self.compliance
        return 1.0 / c if np.isfinite(c) and c > 0 else math.nan

    @property
    def identified(self) -> bool:
        """A usable (finite, positive) compliance was found."""
        return bool(np.isfinite(self.compliance) and self.compliance > 0)

    @property
    def torque_ratio(self) -> float | None:
        """max_torque / torque_limit, or None without a limit."""
        return None if not self.torque_limit else self.max_torque / self.torque_limit

    def row(self) -> dict:
        """Table 5.1 row plus diagnostics, JSON-ready (SI units)."""
        return {
            "joint": self.name,
            "index": self.index + 1,
            "compliance": self.compliance if np.isfinite(self.compliance) else None,
            "stiffness": self.stiffness if np.isfinite(self.stiffness) else None,
            "max_torque": self.max_torque,
            "torque_limit": self.torque_limit,
            "torque_ratio": self.torque_ratio,
            "torque_offset": self.torque_offset,
            "cycles": self.cycles,
            "cycles_positive": self.cycles_positive,
            "cycles_negative": self.cycles_negative,
            "points": self.points,
            "flags": list(self.flags),
            "compliance_noise_corrected": _finite(self.compliance_noise_corrected),
            "noise_bias": _finite(self.noise_bias),
            "noise_bias_relative": _finite(self.noise_bias / self.compliance_noise_corrected)
            if self.identified and np.isfinite(self.compliance_noise_corrected) and self.compliance_noise_corrected > 0
            else None,
            "sigma_torque": _finite(self.sigma_torque),
            "sigma_error": _finite(self.sigma_error),
            "rest_time": _finite(self.rest_time),
            "rest_stretches": self.rest_stretches,
            "starts_loaded": self.starts_loaded,
            "ends_loaded": self.ends_loaded,
        }

    def value(self, estimator: "Estimator" = "thesis") -> float:
        """The compliance by ``estimator``: ``"thesis"`` (section 5.4) or ``"noise_corrected"``."""
        if estimator == "thesis":
            return self.compliance
        if estimator == "noise_corrected":
            return self.compliance_noise_corrected if self.identified else math.nan
        raise InputError(f"estimator must be 'thesis' or 'noise_corrected', got {estimator!r}")


@dataclass(frozen=True)
class IdentificationResult:
    """Per-joint identification results and the settings used."""

    joints: tuple[JointIdentification, ...]
    fraction: float
    source: str
    robot: str | None = None

    @property
    def compliance(self) -> Array:
        """(n,) rad/(N m), nan where not identified."""
        return np.array([j.compliance for j in self.joints])

    @property
    def compliance_noise_corrected(self) -> Array:
        """(n,) noise-corrected loading compliances, rad/(N m), nan where not identified."""
        return np.array([j.value("noise_corrected") for j in self.joints])

    @property
    def missing(self) -> list[str]:
        """Names of joints without a usable compliance."""
        return [j.name for j in self.joints if not j.identified]

    def compliance_map(self, fill: dict[str, float] | None = None, estimator: Estimator = "thesis"
                       ) -> dict[str, float]:
        """joint name -> compliance, rad/(N m).

        Args:
            fill: values for joints without a usable compliance (e.g. the robot model's).
            estimator: ``"thesis"`` (section 5.4's 90 % line) or ``"noise_corrected"``.

        Raises:
            InputError: a joint has no usable compliance and no fill value.
        """
        out = {}
        for j in self.joints:
            v = j.value(estimator)
            if j.identified and np.isfinite(v) and v > 0:
                out[j.name] = float(v)
            elif fill is not None and j.name in fill:
                out[j.name] = float(fill[j.name])
            else:
                why = ("no rest stretch for the torque offset" if j.rest_stretches == 0 else
                       "never loaded" if "not_loaded" in j.flags else f"compliance {v:.3g} <= 0")
                raise InputError(f"joint {j.name} has no usable compliance ({why}, max |tau| "
                                 f"{j.max_torque:.3g} N m); load it in the log or fill it from the model")
        return out

    def table(self) -> list[dict]:
        """Rows of thesis table 5.1 (+ cycles, points, flags), JSON-ready."""
        return [j.row() for j in self.joints]

    def write(self, path: str | Path, fill: dict[str, float] | None = None, estimator: Estimator = "thesis") -> None:
        """Write a compliance YAML file that ``load_robot(..., joint_compliance=path)`` reads, with the
        ``estimator``'s values (the other estimator's values and the noise bias as extra keys)."""
        cmap = self.compliance_map(fill, estimator)
        how = "thesis 5.4" if estimator == "thesis" else "thesis 5.4 corrected for noise (SIMEX)"
        meta = {"source": f"stiffopt identify {self.source} (fraction {self.fraction:g}, {how})"}
        if self.robot:
            meta = {"robot": self.robot, **meta}
        filled = [j.name for j in self.joints if not j.identified]
        if filled:
            meta["filled_from_model"] = filled
        flagged = {j.name: list(j.flags) for j in self.joints if j.flags}
        if flagged:
            meta["flags"] = flagged
        meta["estimator"] = estimator
        other = "noise_corrected" if estimator == "thesis" else "thesis"
        meta[f"compliance_{other}"] = {j.name: float(j.value(other)) for j in self.joints
                                       if j.identified and np.isfinite(j.value(other))}
        meta["noise_bias"] = {j.name: float(j.noise_bias) for j in self.joints
                              if j.identified and np.isfinite(j.noise_bias)}
        write_compliance_file(path, cmap, **meta)


def _moving_average(x: Array, w: int) -> Array:
    if w <= 1:
        return x.copy()
    k = np.ones(w) / w
    pad = w // 2
    xp = np.concatenate([np.full(pad, x[0]), x, np.full(w - 1 - pad, x[-1])])
    return np.convolve(xp, k, mode="valid")


def loading_phases(
    time: ArrayLike,
    torque: ArrayLike,
    *,
    threshold: float,
    point_fraction: float = 0.2,
    smooth_time: float = 0.02,
    min_phase_time: float = 0.05,
) -> list[LoadingPhase]:
    """Find the loads of one joint and their loading phases (rest -> peak, one direction).

    Args:
        time: (N,) s; torque: (N,) N m with the rest offset removed.
        threshold: activity threshold on the smoothed |torque|, N m (> 0).
        point_fraction: loading points need |torque| >= this fraction of the load's peak.
        smooth_time: moving-average window for detection, s.
        min_phase_time: loads shorter than this above the threshold are ignored (spikes), s.
    """
    t = np.asarray(time, dtype=float)
    tau = np.asarray(torque, dtype=float)
    if threshold <= 0 or not np.isfinite(threshold):
        raise InputError(f"threshold must be > 0 N m, got {threshold}")
    dt = float(np.median(np.diff(t)))
    ts = _moving_average(tau, max(1, int(round(smooth_time / dt))))
    active = np.abs(ts) > threshold
    edges = np.diff(active.astype(np.int8), prepend=0, append=0)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    phases = []
    for s, e in zip(starts, ends):
        if t[e - 1] - t[s] < min_phase_time:
            continue
        pk = s + int(np.argmax(np.abs(ts[s:e])))
        d = 1 if ts[pk] > 0 else -1
        seg = np.arange(s, pk + 1)
        raw = tau[seg]
        sel = (np.sign(raw) == d) & (np.abs(raw) >= point_fraction * abs(ts[pk]))
        phases.append(LoadingPhase(direction=d, start=int(s), peak=int(pk), end=int(e),
                                   peak_torque=float(ts[pk]), points=seg[sel]))
    return phases


def _nan_runs(bad: NDArray[np.bool_]) -> tuple[int, int, int]:
    """(count, first run start, first run length) of True samples."""
    idx = np.flatnonzero(bad)
    s = int(idx[0])
    ln = 1
    while s + ln < bad.size and bad[s + ln]:
        ln += 1
    return int(idx.size), s, ln


def identify(
    log: LoadLog | str | Path,
    robot=None,
    *,
    joint_names: Sequence[str] | None = None,
    torque_limit: ArrayLike | None = None,
    fraction: float = 0.9,
    rest_time: float = 1.0,
    point_fraction: float = 0.2,
    noise_sigmas: float = 8.0,
    activity_fraction: float = 0.03,
    smooth_time: float = 0.02,
    min_torque_ratio: float = 0.2,
    min_cycles: int = 3,
    min_points: int = 30,
    nan: Literal["error", "drop"] = "error",
    rest_window: float = 0.25,
    noise_correction: bool = True,
) -> IdentificationResult:
    """Identify each joint's loading compliance from a loading log (thesis section 5.4).

    Args:
        log: a :class:`LoadLog` or a log file (see :func:`read_log`).
        robot: optional :class:`stiffopt.Robot`: joint names and torque limits (``effort_limit``);
            its joint count must match the log's.
        joint_names: names for the joints when no robot is given (default ``joint_1``...).
        torque_limit: (n,) N m, when no robot is given (enables the ``low_torque`` flag).
        fraction: share of loading points below the compliance line, in (0, 1) (thesis: 0.9).
        rest_time: rest needed in total, s: less rest (quiet stretches at the rest level, anywhere
            in the log) is flagged ``not_at_rest``; the offset is their median torque.
        point_fraction: loading points need |torque| >= this share of their load's peak.
        noise_sigmas: activity threshold in rest-window noise standard deviations.
        activity_fraction: activity threshold as a share of the torque limit (or, without a
            limit, of the largest smoothed torque); the larger of the two thresholds is used.
        smooth_time: moving-average window for load detection, s.
        min_torque_ratio, min_cycles, min_points: quality thresholds for the flags.
        nan: ``"error"`` (default: NaN samples raise, naming the column and the run) or
            ``"drop"`` (drop them per joint and flag ``nan_dropped``).
        rest_window: moving window for finding quiet stretches, s.
        noise_correction: also compute the noise-corrected compliance (SIMEX).

    Returns:
        :class:`IdentificationResult`, one :class:`JointIdentification` per joint.
    """
    if not isinstance(log, LoadLog):
        log = read_log(log, n=robot.n if robot is not None else None)
    if not 0.0 < fraction < 1.0:
        raise InputError(f"fraction must be in (0, 1) (thesis 0.9), got {fraction}")
    if nan not in ("error", "drop"):
        raise InputError(f"nan must be 'error' or 'drop', got {nan!r}")
    if not 0.0 <= point_fraction < 1.0:
        raise InputError(f"point_fraction must be in [0, 1), got {point_fraction}")
    if isinstance(rest_time, bool) or not (math.isfinite(rest_time) and 0.0 <= rest_time <= BOUNDS["time"][0]):
        raise InputError(f"rest_time (--rest-time) must be a finite number of seconds >= 0, got {rest_time!r}")
    n = log.n
    if robot is not None:
        if robot.n != n:
            raise InputError(f"{log.source} has {n} joints but robot {robot.name} has {robot.n}")
        names = list(robot.joint_names)
        lim = np.asarray(robot.effort_limit, dtype=float)
    else:
        names = list(joint_names) if joint_names is not None else [f"joint_{j}" for j in range(1, n + 1)]
        if len(names) != n:
            raise ShapeError(f"joint_names has {len(names)} names for {n} joints")
        lim = None if torque_limit is None else np.broadcast_to(np.asarray(torque_limit, float), (n,))
    results = []
    err_all = log.error
    for k in range(n):
        t = log.time
        e = err_all[:, k]
        tau = log.tau_ext[:, k]
        flags: list[str] = []
        bad = ~(np.isfinite(e) & np.isfinite(tau))
        if np.any(bad):
            cnt, s, ln = _nan_runs(bad)
            col = f"tau_ext_{k + 1}" if not np.isfinite(tau[s]) else (
                f"q_msr_{k + 1}" if not np.isfinite(log.q_msr[s, k]) else f"q_cmd_{k + 1}")
            if nan == "error":
                raise InputError(f"{log.source}: {col} has NaN/inf in {cnt} sample(s), first run of {ln} "
                                 f"at t = {t[s]:.6g} s (sample {s}); clean the log or drop them (--drop-nan, or nan='drop' in Python)")
            t, e, tau = t[~bad], e[~bad], tau[~bad]
            flags.append("nan_dropped")
            if t.size < 10:
                raise InputError(f"{log.source}: joint {k + 1} has {t.size} samples without NaN; need >= 10")
        rl = rest_level(t, tau, window=rest_window)
        rest = rl.rest
        dt = float(np.median(np.diff(t)))
        ts0 = _moving_average(tau, max(1, int(round(smooth_time / dt))))
        if not np.isfinite(rl.offset):  # no quiet stretch at all: no offset, no compliance
            results.append(JointIdentification(
                index=k, name=names[k], compliance=math.nan, max_torque=float(np.ptp(ts0)),
                torque_limit=float(lim[k]) if lim is not None else None, torque_offset=math.nan,
                cycles=0, cycles_positive=0, cycles_negative=0, points=0,
                flags=tuple(flags + ["not_at_rest"]), phases=(), time=t, error=e, torque=tau - np.median(tau),
                rest_time=0.0, rest_stretches=0))
            continue
        offset = rl.offset
        tau = tau - offset
        sigma = rl.sigma
        ts = ts0 - offset
        max_torque = float(np.max(np.abs(ts)))
        thr_floor = activity_fraction * (float(lim[k]) if lim is not None else max_torque)
        thr = max(noise_sigmas * sigma, thr_floor)
        if thr <= 0:  # constant torque: nothing to detect
            phases = []
        else:
            phases = loading_phases(t, tau, threshold=thr, point_fraction=point_fraction,
                                    smooth_time=smooth_time)
        if rl.rest_time < rest_time:
            flags.append("not_at_rest")
        phases = [p for p in phases if p.points.size > 0]
        pts = np.concatenate([p.points for p in phases]) if phases else np.zeros(0, dtype=np.int64)
        c = loading_compliance(e[pts], tau[pts], fraction) if pts.size else math.nan
        sig_e = difference_sigma(e, rest)
        sig_t = difference_sigma(tau, rest)
        c_nc = bias = math.nan
        if noise_correction and pts.size and np.isfinite(c) and np.isfinite(sig_e) and np.isfinite(sig_t):
            sx = simex_loading_compliance(e[pts], tau[pts], sig_e, sig_t, fraction, seed=k)
            c_nc, bias = sx.corrected, sx.bias
        npos = sum(p.direction > 0 for p in phases)
        nneg = len(phases) - npos
        if not phases:
            flags.append("not_loaded")
        else:
            if len(phases) < min_cycles:
                flags.append("few_cycles")
            if npos == 0 or nneg == 0:
                flags.append("one_direction")
            if pts.size < min_points:
                flags.append("few_points")
            if not c > 0:
                flags.append("non_positive")
        if lim is not None and max_torque < min_torque_ratio * float(lim[k]):
            flags.append("low_torque")
        results.append(JointIdentification(
            index=k, name=names[k], compliance=c, max_torque=max_torque,
            torque_limit=float(lim[k]) if lim is not None else None, torque_offset=offset,
            cycles=len(phases), cycles_positive=npos, cycles_negative=nneg, points=int(pts.size),
            flags=tuple(flags), phases=tuple(phases), time=t, error=e, torque=tau,
            compliance_noise_corrected=c_nc, noise_bias=bias, sigma_torque=sig_t, sigma_error=sig_e,
            rest_time=rl.rest_time, rest_stretches=rl.stretches,
            starts_loaded=bool(thr > 0 and abs(ts[0]) > thr), ends_loaded=bool(thr > 0 and abs(ts[-1]) > thr)))
    return IdentificationResult(joints=tuple(results), fraction=fraction, source=log.source,
                                robot=getattr(robot, "name", None))


# ---------------------------------------------------------------------------------------- figures
def _save(fig, directory: Path, stem: str, formats: Sequence[str]) -> list[Path]:
    out = []
    for fmt in formats:
        p = directory / f"{stem}.{fmt}"

        save_figure(fig, p, dpi=110, owned=True)  # never over a file stiffopt did not write
        out.append(p)
    return out


def plot_identification(result: IdentificationResult, directory: str | Path, *,
                        trace_joint: int | None = None, formats: Sequence[str] = ("png", "svg")
                        ) -> list[Path]:
    """Figures 5.2 / D.1 (error vs torque per joint, loading points and the fitted line) and 5.1
    (time trace of one load: torque and position error, with the overshoot after release).

    Args:
        result: from :func:`identify`.
        directory: output folder (created).
        trace_joint: 0-based joint for the time trace; default the first identified joint.
        formats: file formats, e.g. ``("png", "svg")``.

    Returns:
        The files written: ``error_vs_torque.<fmt>`` and ``disturbance.<fmt>``.
    """
    from matplotlib.figure import Figure


    d = ensure_dir(directory, "--plots folder")  # a file or a link there is refused
    joints = result.joints
    n = len(joints)
    ncol = min(4, n)
    nrow = int(math.ceil(n / ncol))
    fig = Figure(figsize=(3.4 * ncol, 3.0 * nrow), layout="constrained")
    for k, j in enumerate(joints):
        ax = fig.add_subplot(nrow, ncol, k + 1)
        ax.plot(j.torque, j.error * 1e3, ".", ms=1.5, color="0.7", label="all samples", rasterized=True)
        pts = np.concatenate([p.points for p in j.phases]) if j.phases else np.zeros(0, dtype=int)
        if pts.size:
            ax.plot(j.torque[pts], j.error[pts] * 1e3, ".", ms=2.0, color="C0", label="loading points",
                    rasterized=True)
        if j.identified:
            lo, hi = float(np.min(j.torque)), float(np.max(j.torque))
            x = np.array([min(lo, 0.0), max(hi, 0.0)])
            ax.plot(x, j.compliance * x * 1e3, "-", color="C3",
                    label=f"c = {j.compliance * 1e6:.3g} urad/(N m)")
        title = f"{j.name}" + (f"  [{', '.join(j.flags)}]" if j.flags else "")
        ax.set_title(title, fontsize=8)
        ax.set_xlabel("external torque [N m]")
        ax.set_ylabel("position error [mrad]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, loc="upper left")
    fig.suptitle(f"joint position error vs external torque ({result.fraction:.0%} of loading points "
                 f"below the line), {result.source}", fontsize=9)
    files = _save(fig, d, "error_vs_torque", formats)

    if trace_joint is None:
        ids = [j.index for j in joints if j.phases]
        trace_joint = ids[0] if ids else 0
    if not 0 <= trace_joint < n:
        raise InputError(f"trace_joint must be in 0..{n - 1}, got {trace_joint}")
    j = joints[trace_joint]
    fig = Figure(figsize=(7, 3.6), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    if j.phases:
        p = max(j.phases, key=lambda p: abs(p.peak_torque))
        t0 = j.time[p.start]
        m = (j.time >= t0 - 1.0) & (j.time <= j.time[min(p.end, j.time.size - 1)] + 4.0)
    else:
        t0 = j.time[0]
        m = np.ones(j.time.size, dtype=bool)
    ax.plot(j.time[m] - t0, j.error[m] * 1e3, color="C0", label="position error")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error [mrad]", color="C0")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax2 = ax.twinx()
    ax2.plot(j.time[m] - t0, j.torque[m], color="C1", label="external torque")
    ax2.set_ylabel("external torque [N m]", color="C1")
    # align the two zero lines: torque axis = error axis scaled by the peak ratio
    emax = float(np.max(np.abs(j.error[m]))) * 1e3
    tmax = float(np.max(np.abs(j.torque[m])))
    if emax > 0 and tmax > 0:
        ax2.set_ylim(np.array(ax.get_ylim()) * tmax / emax)
    ax.set_title(f"{j.name} disturbance reaction (overshoot after release: integral wind-up)", fontsize=9)
    ax.grid(True, alpha=0.3)
    files += _save(fig, d, "disturbance", formats)
    return files
