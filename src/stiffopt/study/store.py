"""The results store of a study: one SQLite file (stdlib ``sqlite3``) in the output folder.

Layout (schema version :data:`SCHEMA_VERSION`):

- ``meta(key, value)``: ``app`` (= ``"stiffopt-study"``), ``schema_version``, ``stiffopt_version``,
  ``config_json`` (the normalised study config), ``config_sha256`` (its hash), ``started_at`` (UTC,
  ISO 8601), ``n_targets``, ``targets_sha256`` and ``placements_sha256`` (digests of those tables),
  ``inputs`` (JSON: SHA-256 of every input file the study read and the plugin versions),
  ``joint_names`` (JSON list), ``metrics`` (JSON list, primary first).
- ``targets(target, source, position, orientation, hole, placement, pose)``: the target list,
  ``pose`` the 16 numbers of ``T_base_target`` (row-major), written once with the metadata.
- ``placements(placement, source, position, orientation, orientation_name, x, y, z, frame)``: the
  placements (vice position x orientation) with their drawn position and frame ``T_base_frame``.
- ``results(target, reached, best_metric, worst_metric, data, finished_at, digest)``: one row per
  finished target (``target`` is the primary key, so a target can never be stored twice); ``data``
  is the JSON of its :class:`~stiffopt.study.record.TargetResult` (every metric's best/worst value
  and configuration, margins, evaluated; non-finite numbers ``null``), validated on every read;
  ``digest`` a SHA-256 prefix of the row, checked on every read.
- ``seeding(target, metric, before, after, digest)``: what the neighbour-seeding pass improved.
- ``robust(key, data, digest)``: the re-optimisations of the misplacement test and the placement
  refinement (:mod:`stiffopt.study.robust`), one row per (hole pose, search settings, warm-start
  configurations), ``key`` the SHA-256 of those inputs; a cache: rows are only added, never
  needed to resume the targets (a store without the table gets it when opened for a run).
- ``meta`` key ``recommend``: the recommendation settings last used (``placement_tolerance``,
  ``robust``, ``refine_placement``: not in the config hash, so editing them resumes).

Nothing is ever half-written:

- a new store is built under a temporary name (schema, metadata and targets in one transaction),
  closed, and renamed into place (``os.replace`` is atomic), so a crash leaves either no store or a
  complete empty one;
- results are written in small ``BEGIN IMMEDIATE`` transactions, in WAL mode, as they arrive, so a
  SIGKILL (or a full disk) loses at most the results in flight, never a committed one;
- the run holds an exclusive ``fcntl.flock`` on ``results.sqlite.lock`` (opened with
  ``O_NOFOLLOW``) *and on the database file itself* for its whole life, so a second process on the
  same store is refused even when the lock file has been deleted (the locks die with the process,
  even on SIGKILL).

Nothing read is trusted: every read checks the row digests, the table digests and the config hash,
so a damaged store gives one line naming the damage (never a traceback or silently wrong numbers);
:func:`check_store` (``stiffopt study-check OUT [--repair]``) runs SQLite's integrity check and
salvages the intact rows into a new store (the lost targets are recomputed on resume). Symbolic
links at the store's file names are refused, never followed. Every input file the study read is
recorded with its SHA-256 (``inputs``); a changed file refuses to resume, naming the file.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import hashlib
import json
import os
import socket
import sqlite3
import urllib.parse
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, OutputError, StoreError
from ..fileio import (
    MANIFEST_NAME,
    claim,
    ensure_dir,
    foreign_files,
    json_dumps,
    listing,
    may_write,
    os_reason,
    refuse_symlink,
)
from .record import TargetResult

__all__ = [
    "SCHEMA_VERSION",
    "APP_ID",
    "STORE_NAME",
    "ResultsStore",
    "StoreMeta",
    "StoreRows",
    "StoreCheck",
    "config_hash",
    "read_meta",
    "read_rows",
    "check_store",
    "check_folder",
    "MAX_TARGETS",
]

SCHEMA_VERSION = 2
APP_ID = "stiffopt-study"
STORE_NAME = "results.sqlite"
DAMAGED_NAME = "results.damaged.sqlite"
MAX_TARGETS = 10**9  # sanity bound of a stored target count (the study limit is StudySpec.limits)
_SQLITE_MAGIC = b"SQLite format 3\x00"
_CORE_META = {"app", "schema_version", "stiffopt_version", "config_json", "config_sha256", "started_at",
              "n_targets", "targets_sha256", "placements_sha256", "inputs"}
_SIDE_FILES = ("", "-wal", "-shm", "-journal")

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE targets (
    target INTEGER PRIMARY KEY,
    source INTEGER NOT NULL,
    position INTEGER NOT NULL,
    orientation INTEGER NOT NULL,
    hole INTEGER NOT NULL,
    placement INTEGER NOT NULL,
    pose TEXT NOT NULL
);
CREATE TABLE placements (
    placement INTEGER PRIMARY KEY,
    source INTEGER NOT NULL,
    position INTEGER NOT NULL,
    orientation INTEGER NOT NULL,
    orientation_name TEXT NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
    frame TEXT NOT NULL
);
CREATE TABLE results (
    target INTEGER PRIMARY KEY REFERENCES targets(target),
    reached INTEGER NOT NULL,
    best_metric REAL,
    worst_metric REAL,
    data TEXT NOT NULL,
    finished_at TEXT NOT NULL,
    digest TEXT NOT NULL
);
CREATE TABLE seeding (
    target INTEGER NOT NULL,
    metric TEXT NOT NULL,
    before REAL,
    after REAL,
    digest TEXT NOT NULL,
    PRIMARY KEY (target, metric)
);
CREATE TABLE IF NOT EXISTS robust (
    key TEXT PRIMARY KEY,
    data TEXT NOT NULL,
    digest TEXT NOT NULL
);
"""
_ROBUST_SCHEMA = "CREATE TABLE IF NOT EXISTS robust (key TEXT PRIMARY KEY, data TEXT NOT NULL, digest TEXT NOT NULL)"


def config_hash(config_json: str) -> str:
    """SHA-256 hex digest of the normalised config JSON."""
    return hashlib.sha256(config_json.encode()).hexdigest()


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _digest(*parts: Any) -> str:
    """A 16-hex-digit SHA-256 prefix of a row (floats by repr, so a read-back double matches)."""
    return hashlib.sha256("\x1f".join(repr(p) for p in parts).encode()).hexdigest()[:16]


def _table_digest(rows: Iterable[tuple]) -> str:
    h = hashlib.sha256()
    for r in rows:
        h.update(("\x1f".join(repr(v) for v in r) + "\x1e").encode())
    return h.hexdigest()


def _uri(path: Path) -> str:
    """A read-only SQLite URI for ``path`` ('#', '?' and '%' in folder names escaped)."""
    return f"file:{urllib.parse.quote(str(path))}?mode=ro"


def _hint(path: Path) -> str:
    return (f"run 'stiffopt study-check {str(path.parent)} --repair' to salvage the intact rows, "
            f"or --new to start over")


def _damaged(path: Path, what: str) -> StoreError:
    return StoreError(f"{str(path)!r} is a damaged results store ({what}); {_hint(path)}")


def _sqlite_error(path: Path, exc: sqlite3.Error, doing: str = "reading") -> StoreError:
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if "full" in msg.lower() or getattr(exc, "sqlite_errorcode", None) == 13:  # SQLITE_FULL
        return StoreError(f"cannot write the results store {str(path)!r}: No space left on device; "
                          f"every committed result is kept: free some space and run the same "
                          f"command again to resume")
    code = getattr(exc, "sqlite_errorcode", None)
    primary = code & 0xFF if isinstance(code, int) else None
    if doing == "writing":
        return StoreError(f"cannot write the results store {str(path)!r}: {msg}; every committed "
                          f"result is kept: run the same command again to resume")
    if primary in (10, 14) or "disk i/o" in msg.lower() or "unable to open" in msg.lower():
        # SQLITE_IOERR / SQLITE_CANTOPEN: the file system, not the store (e.g. a full disk: a
        # reader of a WAL store needs room for its -shm file)
        return StoreError(f"cannot read the results store {str(path)!r}: {msg} (a full disk, no "
                          f"permission or a failing drive; free some space and try again)")
    return _damaged(path, msg)


@dataclass(frozen=True)
class StoreMeta:
    """The metadata of a store."""

    schema_version: int
    stiffopt_version: str
    config_json: str
    config_sha256: str
    started_at: str
    n_targets: int
    extra: dict = None  # type: ignore[assignment]
    inputs: dict = field(default_factory=dict)
    targets_sha256: str = ""
    placements_sha256: str = ""

    @property
    def config(self) -> dict[str, Any]:
        return json.loads(self.config_json)


def _first_difference(stored: Any, new: Any, path: str = "") -> str:
    """``"search.starts: 16 -> 17"``: the first key path where two normalised configs differ."""
    if isinstance(stored, dict) and isinstance(new, dict):
        for k in sorted(set(stored) | set(new), key=str):
            sub = f"{path}.{k}" if path else str(k)
            if k not in stored:
                return f"{sub}: added"
            if k not in new:
                return f"{sub}: removed"
            if stored[k] != new[k]:
                return _first_difference(stored[k], new[k], sub)
    elif isinstance(stored, list) and isinstance(new, list) and len(stored) == len(new):
        for i, (a, b) in enumerate(zip(stored, new)):
            if a != b:
                return _first_difference(a, b, f"{path}[{i}]")
    def short(v: Any) -> str:
        t = json.dumps(v)
        return t if len(t) <= 40 else t[:37] + "..."
    return f"{path or 'config'}: {short(stored)} -> {short(new)}"


def _changed_input(stored: Mapping[str, str], new: Mapping[str, str]) -> str | None:
    """``"file 'robot.urdf' changed (sha256 1a2b3c4d5e6f -> ...)"`` or None when equal."""
    for k in sorted(set(stored) | set(new)):
        a, b = stored.get(k), new.get(k)
        if a == b:
            continue
        if k.startswith("xacro "):  # a value the robot description read: never shown
            _, kind, name = k.split(" ", 2)
            what = (f"environment variable {name} read by the xacro file" if kind == "env" else
                    f"xacro argument {name!r}")
            if a is None or b is None:
                return f"{what} is {'read now but was not' if a is None else 'not read now but was'} " \
                       "when the store was written"
            return f"{what} has another value than when the store was written"
        what = k if k.startswith("plugin ") else f"input file {k!r}"
        if a is None:
            return f"{what} is read now but was not when the store was written"
        if b is None:
            return f"{what} was read when the store was written but is not now"
        if k.startswith("plugin "):
            return f"{what} changed ({a} -> {b})"
        return f"{what} changed since the store was written (sha256 {a[:12]} -> {b[:12]})"
    return None


def _check_sqlite_file(path: Path) -> None:
    if path.is_symlink():
        raise StoreError(f"{str(path)!r} is a symbolic link; stiffopt never reads or writes a store "
                         f"through a link (remove it or choose another --out)")
    if path.is_dir():
        raise StoreError(f"{str(path)!r} is a folder, not a results store; remove it or choose "
                         f"another --out")
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
    except OSError as exc:
        raise StoreError(f"cannot read results store {str(path)!r}: {os_reason(exc)}") from None
    if head != _SQLITE_MAGIC:
        raise StoreError(f"{str(path)!r} is not a stiffopt results store (not an SQLite file); "
                         f"remove it or choose another --out")


def _connect(path: Path) -> sqlite3.Connection:
    con = sqlite3.connect(str(path), timeout=10.0, isolation_level=None)  # autocommit; explicit BEGIN
    con.execute("PRAGMA foreign_keys = ON")
    return con


def _connect_ro(path: Path) -> sqlite3.Connection:
    return sqlite3.connect(_uri(path), uri=True, timeout=10.0)


def _store_path(path: str | Path) -> Path:
    path = Path(path)
    return path / STORE_NAME if path.is_dir() else path


def read_meta(path: str | Path) -> StoreMeta:
    """Read and check the metadata of the store at ``path`` (a file or a results folder).

    Raises:
        StoreError: missing, not SQLite, not a stiffopt study store, another schema version, or
            damaged metadata (one line naming the damage).
    """
    path = _store_path(path)
    if not path.exists() and not path.is_symlink():
        raise StoreError(f"no results store at {str(path)!r}")
    _check_sqlite_file(path)
    try:
        con = _connect_ro(path)
        try:
            return _meta_from(con, path)
        finally:
            con.close()
    except sqlite3.DatabaseError as exc:
        raise _sqlite_error(path, exc) from None


def _meta_from(con: sqlite3.Connection, path: Path) -> StoreMeta:
    try:
        rows = dict(con.execute("SELECT key, value FROM meta").fetchall())
    except sqlite3.OperationalError as exc:
        if "no such table" not in str(exc):
            raise
        raise StoreError(f"{str(path)!r} is an SQLite file but not a stiffopt study store (no meta "
                         f"table); remove it or choose another --out") from None
    if rows.get("app") != APP_ID:
        raise StoreError(f"{str(path)!r} is an SQLite file but not a stiffopt study store "
                         f"(app={str(rows.get('app'))[:40]!r}); remove it or choose another --out")
    try:
        version = int(rows["schema_version"])
    except (KeyError, ValueError, TypeError):
        raise _damaged(path, "no valid schema_version in the metadata") from None
    if version != SCHEMA_VERSION:
        raise StoreError(f"{str(path)!r} has store schema version {version}, this stiffopt reads "
                         f"version {SCHEMA_VERSION}; use --new to start over")
    try:
        meta = StoreMeta(schema_version=version, stiffopt_version=str(rows["stiffopt_version"]),
                         config_json=str(rows["config_json"]), config_sha256=str(rows["config_sha256"]),
                         started_at=str(rows["started_at"]), n_targets=int(rows["n_targets"]),
                         extra={k: json.loads(v) for k, v in rows.items() if k not in _CORE_META},
                         inputs=json.loads(rows.get("inputs", "{}")),
                         targets_sha256=str(rows.get("targets_sha256", "")),
                         placements_sha256=str(rows.get("placements_sha256", "")))
    except KeyError as exc:
        raise _damaged(path, f"metadata key {exc} is missing") from None
    except (ValueError, TypeError) as exc:
        raise _damaged(path, f"metadata does not parse: {str(exc).splitlines()[0][:80]}") from None
    if config_hash(meta.config_json) != meta.config_sha256:
        raise _damaged(path, "the stored config does not match its sha256")
    try:
        cfg = json.loads(meta.config_json)
    except ValueError:
        raise _damaged(path, "the stored config is not JSON") from None
    if not isinstance(cfg, dict) or not isinstance(meta.inputs, dict) or not 0 <= meta.n_targets <= MAX_TARGETS:
        raise _damaged(path, "the metadata has values of the wrong kind")
    return meta


# ---------------------------------------------------------------------- validated rows
@dataclass
class StoreRows:
    """Every row of a store, checked (digests, JSON, ranges).

    Attributes:
        meta: the :class:`StoreMeta`.
        targets: ``(target, source, position, orientation, hole, placement, pose)`` rows in order,
            ``pose`` a list of 16 floats (``T_base_target``, row-major).
        placements: ``(placement, source, position, orientation, orientation_name, x, y, z,
            frame)`` rows, ``frame`` a list of 16 floats (``T_base_frame``).
        results: target -> :class:`~stiffopt.study.record.TargetResult`.
        seeding: ``(target, metric, before, after)`` rows in (target, metric) order.
    """

    meta: StoreMeta
    targets: list[tuple]
    placements: list[tuple]
    results: dict[int, TargetResult]
    seeding: list[tuple]
    robust: dict[str, dict] = field(default_factory=dict)


def _pose(text: Any, path: Path, where: str) -> list[float]:
    try:
        v = json.loads(text)
        if not (isinstance(v, list) and len(v) == 16 and all(isinstance(x, (int, float)) for x in v)):
            raise ValueError
    except (ValueError, TypeError):
        raise _damaged(path, f"{where}: not 16 numbers") from None
    return [float(x) for x in v]


def _read_targets(con, path: Path, meta: StoreMeta) -> list[tuple]:
    raw = con.execute("SELECT target, source, position, orientation, hole, placement, pose FROM targets "
                      "ORDER BY target").fetchall()
    if len(raw) != meta.n_targets or [r[0] for r in raw] != list(range(meta.n_targets)):
        raise _damaged(path, f"{len(raw)} target rows, the metadata says {meta.n_targets}")
    if meta.targets_sha256 and _table_digest(raw) != meta.targets_sha256:
        raise _damaged(path, "the targets table does not match its sha256")
    out = []
    for r in raw:
        if not all(isinstance(v, int) for v in r[:6]):
            raise _damaged(path, f"target row {r[0]}: not integers")
        out.append((*r[:6], _pose(r[6], path, f"target {r[0]} pose")))
    return out


def _read_placements(con, path: Path, meta: StoreMeta) -> list[tuple]:
    raw = con.execute("SELECT placement, source, position, orientation, orientation_name, x, y, z, frame "
                      "FROM placements ORDER BY placement").fetchall()
    if meta.placements_sha256 and _table_digest(raw) != meta.placements_sha256:
        raise _damaged(path, "the placements table does not match its sha256")
    return [(*r[:8], _pose(r[8], path, f"placement {r[0]} frame")) for r in raw]


def _result_row(r: tuple, path: Path, n_targets: int) -> tuple[int, TargetResult]:
    """Check one results row ``(target, reached, best, worst, data, finished_at, digest)``: its
    digest, and its data a :class:`TargetResult` of that target."""
    t = r[0]
    if not isinstance(t, int) or not 0 <= t < n_targets:
        raise _damaged(path, f"a results row for target {str(t)[:20]}, which does not exist "
                             f"({n_targets} targets)")
    if r[6] != _digest(*r[:6]):
        raise _damaged(path, f"the results row of target {t} does not match its digest")
    try:
        data = json.loads(r[4])
    except (ValueError, TypeError):
        raise _damaged(path, f"the results row of target {t} is not valid JSON") from None
    if not isinstance(data, dict):
        raise _damaged(path, f"the results row of target {t} is not a result")
    try:
        rec = TargetResult.from_json(data)
    except InputError as exc:
        raise _damaged(path, f"the results row of target {t} is not a result: {exc}") from None
    if rec.target != t:
        raise _damaged(path, f"the results row of target {t} holds target {rec.target}")
    return t, rec


def _seeding_row(r: tuple, path: Path, n_targets: int) -> tuple:
    if not (isinstance(r[0], int) and 0 <= r[0] < n_targets) or r[4] != _digest(*r[:4]):
        raise _damaged(path, f"a seeding row of target {str(r[0])[:20]} does not match its digest")
    return tuple(r[:4])


_RESULT_COLS = "target, reached, best_metric, worst_metric, data, finished_at, digest"


def _iter_results(con, path: Path, n_targets: int, where: str = "", args: tuple = ()
                  ) -> Iterator[tuple[int, TargetResult]]:
    for r in con.execute(f"SELECT {_RESULT_COLS} FROM results {where}", args):
        yield _result_row(r, path, n_targets)


def _read_seeding(con, path: Path, n_targets: int) -> list[tuple]:
    return [_seeding_row(r, path, n_targets) for r in con.execute(
        "SELECT target, metric, before, after, digest FROM seeding ORDER BY target, metric")]


def _read_robust(con, path: Path, keys: Iterable[str] | None = None) -> dict[str, dict]:
    """Rows of the ``robust`` table (all, or those of ``keys``), checked; {} without the table."""
    try:
        if keys is None:
            raw = con.execute("SELECT key, data, digest FROM robust").fetchall()
        else:
            raw = []
            keys = list(keys)
            for k in range(0, len(keys), 500):
                part = keys[k:k + 500]
                raw += con.execute(f"SELECT key, data, digest FROM robust WHERE key IN "
                                   f"({','.join('?' * len(part))})", part).fetchall()
    except sqlite3.OperationalError as exc:
        if "no such table" in str(exc):
            return {}
        raise
    out = {}
    for key, data, digest in raw:
        if digest != _digest(key, data):
            raise _damaged(path, f"a robust row ({str(key)[:12]}) does not match its digest")
        try:
            d = json.loads(data)
        except (ValueError, TypeError):
            raise _damaged(path, f"a robust row ({str(key)[:12]}) is not valid JSON") from None
        if not isinstance(d, dict):
            raise _damaged(path, f"a robust row ({str(key)[:12]}) is not a result")
        out[str(key)] = d
    return out


def _read_all(con, path: Path, meta: StoreMeta) -> StoreRows:
    targets = _read_targets(con, path, meta)
    placements = _read_placements(con, path, meta)
    results = dict(_iter_results(con, path, meta.n_targets))
    return StoreRows(meta, targets, placements, results, _read_seeding(con, path, meta.n_targets),
                     _read_robust(con, path))


def read_rows(path: str | Path) -> StoreRows:
    """Every row of the store at ``path`` (a file or a results folder), read-only and checked.

    Raises:
        StoreError: missing, foreign or damaged (one line naming the damage).
    """
    path = _store_path(path)
    meta = read_meta(path)
    try:
        con = _connect_ro(path)
        try:
            return _read_all(con, path, meta)
        finally:
            con.close()
    except sqlite3.DatabaseError as exc:
        raise _sqlite_error(path, exc) from None


# ---------------------------------------------------------------------- the open store
class ResultsStore:
    """An open results store holding the run lock. Use :meth:`open` (a context manager).

    Attributes:
        path: the SQLite file.
        meta: its :class:`StoreMeta`.
    """

    def __init__(self, path: Path, con: sqlite3.Connection, lock_fd: int, meta: StoreMeta) -> None:
        self.path = path
        self._con = con
        self._lock_fd = lock_fd
        self.meta = meta
        self._finished: set[int] = set()
        self._seeded: set[int] = set()

    # ------------------------------------------------------------------ opening
    @classmethod
    @contextlib.contextmanager
    def open(
        cls,
        out_dir: str | Path,
        *,
        config_json: str,
        targets: "Mapping[str, np.ndarray]",
        stiffopt_version: str,
        placements: Iterable[Any] = (),
        extra_meta: Mapping[str, Any] | None = None,
        new: bool = False,
        inputs: Mapping[str, str] | None = None,
        force: bool = False,
    ) -> Iterator["ResultsStore"]:
        """Open (or create) ``out_dir/results.sqlite`` for a run, holding the exclusive run lock.

        Args:
            out_dir: the results folder (created if missing).
            config_json: the normalised config JSON; its hash must match an existing store's.
            targets: target table, arrays ``source, position, orientation, hole, placement`` (T,)
                and ``T_base_target`` (T, 4, 4).
            stiffopt_version: written to new stores; an existing store must have the same.
            placements: :class:`stiffopt.study.targets.Placement` objects, stored with new stores.
            extra_meta: more metadata for new stores (JSON-encoded), e.g. ``joint_names``.
            new: discard an existing store (of any config) and start over; a file at
                ``results.sqlite`` that stiffopt did not write is never deleted.
            force: write into an existing folder that holds other files and no stiffopt store
                (beside them: a file stiffopt did not write is never overwritten).
            inputs: ``{file: sha256, "plugin ...": version}`` of everything the study read
                (:func:`stiffopt.fileio.record_inputs`); an existing store must have the same.

        Raises:
            StoreError: another process holds the store, or the existing store is damaged,
                foreign, from another config, other input files or another stiffopt version
                (unless ``new``).
            OutputError: the folder cannot be created or written (full disk, a link, a file), or
                it holds other files and no stiffopt store (unless ``force``).
        """
        out = Path(out_dir)
        if str(out_dir) == "":
            raise OutputError("--out is an empty path; give a results folder")
        for part in out.parts:
            if len(os.fsencode(part)) > 255:
                raise OutputError(f"--out {str(out)[:120]!r}...: File name too long (a folder name of "
                                  f"{len(os.fsencode(part))} bytes; at most 255)")
        if out.exists() and not out.is_dir():
            raise StoreError(f"--out {str(out)!r} exists and is not a folder")
        ensure_dir(out, "--out folder")  # refuses a link or a file at --out
        path = out / STORE_NAME
        for suffix in _SIDE_FILES:
            refuse_symlink(str(path) + suffix, "results store file")
        _check_folder(out, path, force)
        ours = _ours(path)
        if new and path.exists() and not ours:
            raise StoreError(f"--new: {str(path)!r} is not a stiffopt results store "
                             f"({_what_it_is(path)}); stiffopt never deletes a file it did not "
                             f"write (move it away, or choose another --out)")
        if os.path.lexists(path) and not ours and not new:
            read_meta(path)  # refuses the foreign file with the store's own message
        lock = out / (STORE_NAME + ".lock")
        if not ours:
            claim(lock, "results store lock file")
        lock_fd = _acquire_lock(lock)
        db_fd = None
        con = None
        inputs = dict(inputs or {})
        try:
            digest = config_hash(config_json)
            # leftovers of a creation that was killed before its rename (we hold the lock)
            for stale in out.glob(f".{STORE_NAME}.*.tmp*"):
                with contextlib.suppress(OSError):
                    stale.unlink()
            if path.exists():
                db_fd = _lock_db(path)  # refuses while another run holds it, lock file or not
            if new:
                for suffix in _SIDE_FILES:
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(str(path) + suffix)
                if db_fd is not None:
                    _release(db_fd)
                    db_fd = None
            if not path.exists():
                claim(path, "results store")
                db_fd = _create(path, config_json, digest, stiffopt_version, targets, list(placements),
                                dict(extra_meta or {}), inputs)
            meta = read_meta(path)
            if meta.config_sha256 != digest:
                change = _first_difference(meta.config, json.loads(config_json))
                raise StoreError(
                    f"{str(path)!r} holds a study with another config ({change}; sha256 "
                    f"{meta.config_sha256[:12]}, this config {digest[:12]}); use --new to discard "
                    f"it, or another --out")
            changed = _changed_input(meta.inputs, inputs)
            if changed:
                raise StoreError(f"{str(path)!r} cannot be resumed: {changed}; use --new to start "
                                 f"over with the new inputs, or restore the old ones")
            if meta.stiffopt_version != stiffopt_version:
                raise StoreError(
                    f"{str(path)!r} was written by stiffopt {meta.stiffopt_version}, this is "
                    f"stiffopt {stiffopt_version}; use --new to start over")
            try:
                con = _connect(path)
                con.execute("PRAGMA journal_mode = WAL")
                con.execute("PRAGMA synchronous = NORMAL")
                con.execute(_ROBUST_SCHEMA)  # stores written before the table existed
                # every row is checked now, so that a damaged store fails before any work
                _read_targets(con, path, meta)
                _read_placements(con, path, meta)
                finished = {t for t, _ in _iter_results(con, path, meta.n_targets)}
                seeded = {r[0] for r in _read_seeding(con, path, meta.n_targets)}
            except sqlite3.DatabaseError as exc:
                raise _sqlite_error(path, exc) from None
            store = cls(path, con, lock_fd, meta)
            store._finished = finished
            store._seeded = seeded
            yield store
        finally:
            if con is not None:
                con.close()
            if db_fd is not None:  # after the connection: closing an fd of the file drops its locks
                _release(db_fd)
            _release(lock_fd)

    # ------------------------------------------------------------------ reading
    def finished(self) -> set[int]:
        """Indices of the targets with a stored result (checked when the store was opened)."""
        return set(self._finished)

    def seeded(self) -> set[int]:
        """Targets the neighbour-seeding pass has processed."""
        return set(self._seeded)

    def _read(self, where: str = "", args: tuple = ()) -> dict[int, TargetResult]:
        try:
            return dict(_iter_results(self._con, self.path, self.meta.n_targets, where, args))
        except sqlite3.DatabaseError as exc:
            raise _sqlite_error(self.path, exc) from None

    def all_results(self) -> dict[int, TargetResult]:
        """Target -> stored result (every row checked)."""
        return self._read()

    def count(self) -> int:
        return len(self._finished)

    def result(self, target: int) -> TargetResult | None:
        return self._read("WHERE target = ?", (int(target),)).get(int(target))

    def seeding_rows(self) -> list[tuple]:
        """``(target, metric, before, after)`` rows of the neighbour-seeding pass."""
        try:
            return [_seeding_row(r, self.path, self.meta.n_targets) for r in self._con.execute(
                "SELECT target, metric, before, after, digest FROM seeding ORDER BY target, metric")]
        except sqlite3.DatabaseError as exc:
            raise _sqlite_error(self.path, exc) from None

    # ------------------------------------------------------------------ writing
    def write_results(self, results: Iterable[TargetResult | Mapping[str, Any]]) -> int:
        """Store finished targets in one small transaction; already stored targets are skipped.

        Each result is a :class:`~stiffopt.study.record.TargetResult` (or its JSON data, validated).

        Returns:
            the number of rows written.

        Raises:
            StoreError: the disk is full or the file cannot be written (the committed results
                are kept; the run can be resumed).
        """
        rows = []
        seen: set[int] = set()
        now = _now()
        for r in map(TargetResult.coerce, results):
            t = r.target
            if t in self._finished or t in seen:
                continue
            seen.add(t)
            row = (t, int(r.reached), _real(r.best_metric), _real(r.worst_metric), json_dumps(r), now)
            rows.append((*row, _digest(*row)))
        if not rows:
            return 0
        with self._transaction() as con:
            before = con.total_changes
            con.executemany("INSERT OR IGNORE INTO results VALUES (?, ?, ?, ?, ?, ?, ?)", rows)
            n = con.total_changes - before
        self._finished.update(seen)
        return n

    def replace_seeded(self, result: TargetResult) -> None:
        """Store a neighbour-seeded result: overwrite the stored target where a metric improved
        (lower primary cost, see ``result.improvements``) and log ``(metric, before, after)``
        for every metric, improved or not, so that the pass can resume."""
        improvements = result.improvements
        t = result.target
        with self._transaction() as con:
            if result.improved:
                row = (t, int(result.reached), _real(result.best_metric), _real(result.worst_metric),
                       json_dumps(result), _now())
                con.execute("UPDATE results SET reached = ?, best_metric = ?, worst_metric = ?, data = ?, "
                            "finished_at = ?, digest = ? WHERE target = ?",
                            (*row[1:], _digest(*row), t))
            srows = []
            for m, b, a in improvements:
                srow = (t, str(m), _real(b), _real(a))
                srows.append((*srow, _digest(*srow)))
            con.executemany("INSERT OR REPLACE INTO seeding VALUES (?, ?, ?, ?, ?)", srows)
        self._seeded.add(t)

    def robust_rows(self, keys: Iterable[str] | None = None) -> dict[str, dict]:
        """Stored re-optimisations (``robust`` table) by key: all, or those of ``keys``."""
        try:
            return _read_robust(self._con, self.path, keys)
        except sqlite3.DatabaseError as exc:
            raise _sqlite_error(self.path, exc) from None

    def write_robust(self, rows: Mapping[str, Mapping[str, Any]]) -> None:
        """Store re-optimisations ``{key: data}`` in one transaction (existing keys kept)."""
        out = []
        for k, d in rows.items():
            data = json_dumps(d)
            out.append((str(k), data, _digest(str(k), data)))
        if out:
            with self._transaction() as con:
                con.executemany("INSERT OR IGNORE INTO robust VALUES (?, ?, ?)", out)

    def set_meta(self, key: str, value: Any) -> None:
        """Set a non-core metadata entry (JSON), e.g. ``recommend``."""
        if key in _CORE_META:
            raise ValueError(f"{key!r} is a core metadata key")
        with self._transaction() as con:
            con.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json_dumps(value)))
        self.meta.extra[key] = json.loads(json_dumps(value))

    @classmethod
    @contextlib.contextmanager
    def open_existing(cls, out_dir: str | Path) -> Iterator["ResultsStore"]:
        """Open an existing store as it is (no config or input check), holding the run lock: for
        re-ranking (``stiffopt recommend``), which adds only ``robust`` rows and metadata.

        Raises:
            StoreError: no store, another process holds it, or it is damaged.
        """
        out = Path(out_dir)
        path = out / STORE_NAME
        for suffix in _SIDE_FILES:
            refuse_symlink(str(path) + suffix, "results store file")
        if not path.is_file():
            raise StoreError(f"{str(out)!r} holds no results store ({STORE_NAME}); run 'stiffopt "
                             f"study CONFIG --out {str(out)}' first")
        lock_fd = _acquire_lock(out / (STORE_NAME + ".lock"))
        db_fd = con = None
        try:
            db_fd = _lock_db(path)
            meta = read_meta(path)
            try:
                con = _connect(path)
                con.execute("PRAGMA journal_mode = WAL")
                con.execute(_ROBUST_SCHEMA)
                finished = {t for t, _ in _iter_results(con, path, meta.n_targets)}
            except sqlite3.DatabaseError as exc:
                raise _sqlite_error(path, exc) from None
            store = cls(path, con, lock_fd, meta)
            store._finished = finished
            yield store
        finally:
            if con is not None:
                con.close()
            if db_fd is not None:
                _release(db_fd)
            _release(lock_fd)

    @contextlib.contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        con = self._con
        try:
            con.execute("BEGIN IMMEDIATE")
        except sqlite3.DatabaseError as exc:
            raise _sqlite_error(self.path, exc, "writing") from None
        try:
            yield con
            con.execute("COMMIT")
        except sqlite3.DatabaseError as exc:
            with contextlib.suppress(sqlite3.Error):
                con.execute("ROLLBACK")
            raise _sqlite_error(self.path, exc, "writing") from None
        except BaseException:
            with contextlib.suppress(sqlite3.Error):
                con.execute("ROLLBACK")
            raise


_HELD: set[int] = set()


def held_lock_fds() -> set[int]:
    """File descriptors of the run locks this process holds (worker processes close them)."""
    return set(_HELD)


def _release(fd: int) -> None:
    _HELD.discard(fd)
    with contextlib.suppress(OSError):
        os.close(fd)  # releases the flock


def _busy(folder: Path) -> StoreError:
    return StoreError(f"results store in {str(folder)!r} is in use by another stiffopt process; "
                      f"wait for it to finish or choose another --out")


def check_folder(out_dir: str | Path, force: bool = False) -> bool:
    """Check a study's ``--out`` before any work: a link or a file there is refused; an existing
    folder that holds files but neither a stiffopt store nor stiffopt's manifest is refused
    (unless ``force``) with one line listing some of what is there. Returns whether the folder
    exists.

    Raises:
        OutputError: one line naming the folder (and some of its entries).
    """
    out = Path(out_dir)
    refuse_symlink(out, "--out folder")
    if not os.path.lexists(out):
        return False
    if not out.is_dir():
        raise OutputError(f"--out {str(out)!r} exists and is not a folder")
    for suffix in _SIDE_FILES + (".lock",):  # a link at a store name: the link's own message
        if os.path.islink(str(out / STORE_NAME) + suffix):
            raise StoreError(f"{str(out / STORE_NAME) + suffix!r} is a symbolic link; stiffopt never "
                             f"reads or writes a store through a link (remove it or choose another --out)")
    _check_folder(out, out / STORE_NAME, force)
    return True


def _check_folder(out: Path, store: Path, force: bool) -> None:
    if force or os.path.lexists(store) or os.path.lexists(out / MANIFEST_NAME):
        return
    foreign = foreign_files(out)
    if foreign:
        raise OutputError(f"--out {str(out)!r} is not empty and holds no stiffopt study "
                          f"({len(foreign)} entries: {listing(foreign)}); choose a new or empty "
                          f"folder, or give --force to write beside them (stiffopt never "
                          f"overwrites a file it did not write)")


def _ours(path: Path) -> bool:
    """Is the file at ``path`` stiffopt's store: listed in the folder's manifest, or an SQLite
    file with stiffopt's ``meta.app`` (a store written before manifests, or damaged elsewhere)?
    False when nothing is there."""
    if not os.path.lexists(path):
        return False
    if may_write(path):  # listed in the manifest
        return True
    return _what_it_is(path) == "a stiffopt store"


def _what_it_is(path: Path) -> str:
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
    except OSError as exc:
        return f"unreadable: {os_reason(exc)}"
    if head != _SQLITE_MAGIC:
        return "not an SQLite file"
    try:
        con = _connect_ro(path)
        try:
            row = con.execute("SELECT value FROM meta WHERE key = 'app'").fetchone()
        finally:
            con.close()
    except sqlite3.DatabaseError:
        return "an SQLite file without stiffopt's meta table"
    if row is None or row[0] != APP_ID:
        return "an SQLite file of another application"
    return "a stiffopt store"


def _acquire_lock(lock_path: Path) -> int:
    try:
        fd = os.open(str(lock_path), os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | getattr(os, "O_NOFOLLOW", 0),
                     0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise StoreError(f"{str(lock_path)!r} is a symbolic link; stiffopt never writes through "
                             f"links (remove it)") from None
        raise StoreError(f"cannot write in the results folder {str(lock_path.parent)!r}: "
                         f"{os_reason(exc)}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise _busy(lock_path.parent) from None
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
    except OSError:
        pass  # informational only (e.g. a full disk): the flock is what counts
    _HELD.add(fd)
    return fd


def _lock_db(path: Path) -> int:
    """An exclusive ``flock`` on the database file itself (independent of SQLite's own POSIX locks),
    so that deleting the lock file does not let a second writer in."""
    try:
        fd = os.open(str(path), os.O_RDONLY | os.O_CLOEXEC | getattr(os, "O_NOFOLLOW", 0))
    except OSError as exc:
        raise StoreError(f"cannot open the results store {str(path)!r}: {os_reason(exc)}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise _busy(path.parent) from None
    _HELD.add(fd)
    return fd


def _create(path: Path, config_json: str, digest: str, version: str,
            targets: Mapping[str, np.ndarray], placements: list, extra_meta: dict,
            inputs: Mapping[str, str] | None = None) -> int:
    """Build a complete new store under a temporary name, lock it and rename it into place;
    returns the file descriptor holding the lock on the database file."""
    T = np.asarray(targets["T_base_target"], dtype=float)
    n = T.shape[0]
    rows = [(i, int(targets["source"][i]), int(targets["position"][i]), int(targets["orientation"][i]),
             int(targets["hole"][i]), int(targets["placement"][i]),
             json.dumps([float(v) for v in T[i].reshape(-1)])) for i in range(n)]
    prow = [(int(p.index), int(p.source), int(p.position), int(p.orientation), str(p.orientation_name),
             float(p.xyz[0]), float(p.xyz[1]), float(p.xyz[2]),
             json.dumps([float(v) for v in np.asarray(p.T_base_frame).reshape(-1)])) for p in placements]
    meta = {"app": APP_ID, "schema_version": str(SCHEMA_VERSION), "stiffopt_version": version,
            "config_json": config_json, "config_sha256": digest, "started_at": _now(),
            "n_targets": str(n), "targets_sha256": _table_digest(rows),
            "placements_sha256": _table_digest(prow),
            "inputs": json.dumps(dict(inputs or {}), sort_keys=True)}
    meta.update({k: json_dumps(v) for k, v in extra_meta.items()})
    return _build(path, meta, rows, prow)


def _build(path: Path, meta: Mapping[str, str], rows: list, prow: list, results: list = (),
           seeding: list = ()) -> int:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    for suffix in _SIDE_FILES:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(str(tmp) + suffix)

    def cleanup():
        for suffix in _SIDE_FILES:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(str(tmp) + suffix)

    try:
        con = _connect(tmp)
    except sqlite3.DatabaseError as exc:
        cleanup()
        raise _sqlite_error(path, exc, "writing") from None
    try:
        con.execute("BEGIN IMMEDIATE")
        for stmt in filter(None, (s.strip() for s in _SCHEMA.split(";"))):
            con.execute(stmt)
        con.executemany("INSERT INTO meta VALUES (?, ?)", list(meta.items()))
        con.executemany("INSERT INTO targets VALUES (?, ?, ?, ?, ?, ?, ?)", rows)
        con.executemany("INSERT INTO placements VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)", prow)
        con.executemany("INSERT INTO results VALUES (?, ?, ?, ?, ?, ?, ?)", list(results))
        con.executemany("INSERT INTO seeding VALUES (?, ?, ?, ?, ?)", list(seeding))
        con.execute("COMMIT")
    except sqlite3.DatabaseError as exc:
        con.close()
        cleanup()
        raise _sqlite_error(path, exc, "writing") from None
    except BaseException:
        con.close()
        cleanup()
        raise
    con.close()
    try:
        fd = _lock_db(tmp)
    except BaseException:
        cleanup()
        raise
    try:
        os.fsync(fd)
        os.replace(tmp, path)
    except OSError as exc:
        _release(fd)
        cleanup()
        raise StoreError(f"cannot write the results store {str(path)!r}: {os_reason(exc)}") from None
    return fd


# ---------------------------------------------------------------------- checking and repair
@dataclass
class StoreCheck:
    """What :func:`check_store` found.

    Attributes:
        path: the store.
        integrity: SQLite's ``PRAGMA integrity_check`` lines (``["ok"]`` when intact).
        problems: one line per damage found (empty when the store is intact).
        n_targets: targets of the study (0 when the metadata is lost).
        results_intact: results rows that are intact.
        lost_results: targets whose results row was lost (recomputed on resume).
        lost_seeding: targets whose seeding rows were lost (their result is dropped too).
        repaired: a new store was written (the damaged one kept as ``results.damaged.sqlite``).
    """

    path: Path
    integrity: list[str]
    problems: list[str]
    n_targets: int = 0
    results_intact: int = 0
    lost_results: list[int] = field(default_factory=list)
    lost_seeding: list[int] = field(default_factory=list)
    repaired: bool = False

    @property
    def ok(self) -> bool:
        return not self.problems

    def lines(self) -> list[str]:
        """A short human-readable account (one finding per line)."""
        out = [f"{self.path}: SQLite integrity check: {'ok' if self.integrity == ['ok'] else '; '.join(self.integrity[:3])}"]
        if self.ok:
            out.append(f"intact: {self.results_intact} of {self.n_targets} targets have a result; "
                       f"nothing lost")
            return out
        out += [f"damage: {p}" for p in self.problems[:10]]
        if len(self.problems) > 10:
            out.append(f"damage: ... and {len(self.problems) - 10} more")
        lost = sorted(set(self.lost_results) | set(self.lost_seeding))
        shown = ", ".join(map(str, lost[:20])) + (", ..." if len(lost) > 20 else "")
        out.append(f"salvageable: {self.results_intact} of {self.n_targets} target results intact; "
                   f"lost: {len(lost)} targets{(' (' + shown + ')') if lost else ''}, recomputed on resume")
        if self.repaired:
            out.append(f"repaired: a new store holds the intact rows; the damaged one is kept as "
                       f"{str(self.path.with_name(DAMAGED_NAME))!r}")
        return out


def check_store(out_dir: str | Path, *, repair: bool = False) -> StoreCheck:
    """Check a results store (SQLite integrity check, every row's digest and JSON) and, with
    ``repair``, salvage the intact rows into a new store in its place (the damaged file is kept as
    ``results.damaged.sqlite``). Targets whose rows were lost are recomputed when the study is
    resumed; the resumed store then equals an undamaged one (for studies without neighbour
    seeding; with it, a target whose seeding rows were lost is recomputed and re-seeded).

    Raises:
        StoreError: no store, a foreign file, another process holds it, or the metadata or the
            target table is damaged (nothing to salvage: use ``--new``).
    """
    out = Path(out_dir)
    path = out / STORE_NAME if out.is_dir() else out
    out = path.parent
    if not path.exists():
        raise StoreError(f"no results store at {str(path)!r}")
    _check_sqlite_file(path)
    lock_fd = _acquire_lock(out / (STORE_NAME + ".lock"))
    db_fd = None
    try:
        db_fd = _lock_db(path)
        report = _salvage(path)
        if repair and not report.ok:
            _repair(path, report)
            report.repaired = True
        return report
    finally:
        if db_fd is not None:
            _release(db_fd)
        _release(lock_fd)


def _salvage(path: Path) -> StoreCheck:
    try:
        con = _connect_ro(path)
    except sqlite3.DatabaseError as exc:
        raise _sqlite_error(path, exc) from None
    try:
        try:
            integrity = [" ".join(str(r[0]).split()) for r in
                         con.execute("PRAGMA integrity_check(20)").fetchall()]
        except sqlite3.DatabaseError as exc:
            integrity = [" ".join(str(exc).split())]
        problems = [] if integrity == ["ok"] else [f"SQLite: {integrity[0]}"]
        try:
            meta = _meta_from(con, path)
        except StoreError as exc:
            raise StoreError(f"{exc}; the metadata is lost, nothing can be salvaged: use --new"
                             ) from None
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{str(path)!r}: the metadata is unreadable ({exc}); nothing can be "
                             f"salvaged: use --new") from None
        try:
            rows_t = _read_targets(con, path, meta)
            rows_p = _read_placements(con, path, meta)
        except (StoreError, sqlite3.DatabaseError) as exc:
            raise StoreError(f"{str(path)!r}: the target list is damaged ({str(exc)[:160]}); nothing "
                             f"can be salvaged: use --new") from None
        report = StoreCheck(path, integrity, problems, meta.n_targets)
        report._meta = meta  # type: ignore[attr-defined]
        report._targets = rows_t  # type: ignore[attr-defined]
        report._placements = rows_p  # type: ignore[attr-defined]
        good_results: list[tuple] = []
        good_seeding: list[tuple] = []
        lost_results, lost_seeding = [], []
        n_rows = None
        try:
            n_rows = con.execute("SELECT COUNT(*) FROM results").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            problems.append(f"results table: {exc}")
        for t in range(meta.n_targets):  # one primary-key lookup per target: a damaged page
            try:                          # loses only the rows on it
                r = con.execute("SELECT target, reached, best_metric, worst_metric, data, finished_at, "
                                "digest FROM results WHERE target = ?", (t,)).fetchone()
                if r is not None:
                    _result_row(r, path, meta.n_targets)
                    good_results.append(r)
            except (StoreError, sqlite3.DatabaseError) as exc:
                lost_results.append(t)
                problems.append(f"target {t}: {_short_damage(exc)}")
            try:
                srows = con.execute("SELECT target, metric, before, after, digest FROM seeding WHERE "
                                    "target = ? ORDER BY metric", (t,)).fetchall()
                for s in srows:
                    _seeding_row(s, path, meta.n_targets)
                good_seeding += srows
            except (StoreError, sqlite3.DatabaseError) as exc:
                lost_seeding.append(t)
                problems.append(f"seeding of target {t}: {_short_damage(exc)}")
        if n_rows is not None and n_rows > len(good_results) + len(lost_results):
            try:
                stray = con.execute("SELECT COUNT(*) FROM results WHERE target < 0 OR target >= ?",
                                    (meta.n_targets,)).fetchone()[0]
            except sqlite3.DatabaseError:
                stray = n_rows - len(good_results) - len(lost_results)
            if stray:
                problems.append(f"{stray} results rows for targets that do not exist (dropped)")
        # a target whose seeding rows were lost is recomputed from scratch (result dropped too)
        drop = set(lost_seeding)
        good_results = [r for r in good_results if r[0] not in drop]
        good_seeding = [s for s in good_seeding if s[0] not in drop and s[0] not in set(lost_results)]
        report.results_intact = len(good_results)
        report.lost_results = lost_results
        report.lost_seeding = sorted(drop)
        report._results = good_results  # type: ignore[attr-defined]
        report._seeding = good_seeding  # type: ignore[attr-defined]
        return report
    finally:
        con.close()


def _short_damage(exc: Exception) -> str:
    msg = str(exc)
    if "(" in msg and "damaged results store" in msg:
        msg = msg[msg.index("(") + 1:msg.rindex(")")] if ")" in msg else msg
    return msg.splitlines()[0][:120] if msg else type(exc).__name__


def _repair(path: Path, report: StoreCheck) -> None:
    meta: StoreMeta = report._meta  # type: ignore[attr-defined]
    con = _connect_ro(path)
    try:
        raw_meta = dict(con.execute("SELECT key, value FROM meta").fetchall())
        trows = con.execute("SELECT target, source, position, orientation, hole, placement, pose FROM "
                            "targets ORDER BY target").fetchall()
        prows = con.execute("SELECT placement, source, position, orientation, orientation_name, x, y, z, "
                            "frame FROM placements ORDER BY placement").fetchall()
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"{str(path)!r}: cannot re-read the metadata for the repair ({exc}); use "
                         f"--new") from None
    finally:
        con.close()
    assert len(trows) == meta.n_targets
    fd = None
    damaged = path.with_name(DAMAGED_NAME)
    for suffix in _SIDE_FILES:  # the damaged copy never replaces a file stiffopt did not write
        if Path(str(path) + suffix).exists():
            claim(str(damaged) + suffix, "damaged copy of the store")
    try:
        tmp_fd = _build(path.with_name(path.name + ".repair"), raw_meta, trows, prows,
                        report._results, report._seeding)  # type: ignore[attr-defined]
        fd = tmp_fd
        repaired = path.with_name(path.name + ".repair")
        for suffix in _SIDE_FILES:
            src = Path(str(path) + suffix)
            if src.exists():
                os.replace(src, str(damaged) + suffix)
        os.replace(repaired, path)
    except OSError as exc:
        raise StoreError(f"cannot write the repaired store {str(path)!r}: {os_reason(exc)}") from None
    finally:
        if fd is not None:
            _release(fd)


def _real(v: Any) -> float | None:
    if v is None:
        return None
    f = float(v)
    return f if np.isfinite(f) else None
