"""The telemetry database: the record of the plant, one row per cycle and one per event (SQLite, WAL).

Schema (version :data:`SCHEMA_VERSION`)::

    meta(key TEXT PRIMARY KEY, value TEXT)   schema_version, created_utc, provenance (JSON),
                                             cables (JSON list of names: the order of the arrays)
    cycles(cycle INTEGER PRIMARY KEY,        0, 1, 2, ... contiguous within a database
           time_utc TEXT,                    ISO-8601 with microseconds, UTC
           state TEXT,                       IDLE | TRACKING | HOLD | STOW | ESTOP
           target_x_m .. target_z_m, target_qx .. target_qw     target pose T_W_R (NULL: none)
           measured_valid INTEGER, measured_x_m .. measured_qw  measured pose T_W_R (NULL: none)
           measured_covariance TEXT,         JSON 6x6 over (rotation vector, translation) [rad, m]
           commands_m TEXT,                  JSON list: cable length set-points, one per cable [m]
           drum_angles_rad TEXT,             JSON list, one per cable, or NULL (not measured) [rad]
           tensions_n TEXT,                  JSON list, one per cable, or NULL (not measured) [N]
           latency_s TEXT)                   JSON object: stage name -> latency of this cycle [s]
    events(event INTEGER PRIMARY KEY, time_utc TEXT, cycle INTEGER, kind TEXT, from_state TEXT,
           to_state TEXT, reason TEXT)
    runs(run INTEGER PRIMARY KEY,            0, 1, ...: one per start of the service on this file
         started_utc TEXT, first_cycle INTEGER,   when it started (the wall's time), its first cycle
         resumed INTEGER, provenance TEXT)   1: it resumed the cycles before it (a restart); JSON
    truth(cycle INTEGER PRIMARY KEY,         only in twin runs (created on the first write): the
          x_m .. z_m, qx .. qw)              twin's true receiver pose T_W_R at the cycle's time,
                                             before the cycle's command moved it (version 1: after)
    models(model INTEGER PRIMARY KEY,        only with online identification (created on the first
           time_utc TEXT, cycle INTEGER,     write): each identified model the controller took, from
           kinematics TEXT, towers TEXT,     that cycle on; identification: JSON (names, units,
           identification TEXT)              estimate, sigma, prior_sigma, info: cdpr.identify's
                                             Identification.to_record); a restart resumes with the last
                                             (runtime.resume); optional as truth is: no new version

The 6x6 covariance is one JSON text, not 21 upper-triangle columns: it reads back with one
``json.loads`` and stays queryable in SQL (``json_extract(measured_covariance, '$[3][3]')``), and the
arrays whose length is the plant's cable count use the same form. Poses are a position and a unit
quaternion (x, y, z, w: scipy's order), so a row reads without the package.

Crash safety: the database is in WAL mode with ``synchronous=NORMAL`` and every cycle is its own
transaction (or a bounded batch of ``batch`` cycles). SQLite then guarantees (https://sqlite.org/wal.html,
https://sqlite.org/pragma.html#pragma_synchronous) that the file is never corrupt, whatever kills the
writer: a committed transaction survives a crash of the process (``kill -9``) in full, so at most the
cycles not yet committed are lost (the one being written, or the open batch); after a power loss or
an operating-system crash, the transactions since the last WAL sync may roll back, never more, and
the file is still consistent. ``synchronous="FULL"`` makes each commit durable against power loss too,
at the cost of one fsync per cycle.

Versions: 2 added the ``runs`` table (a service restarted on its database appends to it, as a new
run) and the truth's time (before the cycle's command: the twin's drives have a response time).
Readers read versions 1 and 2; the writer appends to version 2 only (a version-1 file is refused
with what to do: its truth has the other meaning, so the two would not mix in one summary).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np
from cabletrack.exchange.provenance import provenance as _provenance
from cabletrack.geometry.transforms import quat_xyzw_from_R

from .states import Event

__all__ = ["SCHEMA_VERSION", "TelemetryError", "CycleRecord", "TelemetryWriter", "read_meta", "read_cycles",
           "read_events", "read_truth", "read_runs", "read_models", "schema_version", "flat_tables"]

SCHEMA_VERSION = 2
APPENDS_TO = 2  # the oldest version the writer appends to

_POSE = ("x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")
_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS cycles (
    cycle INTEGER PRIMARY KEY,
    time_utc TEXT NOT NULL,
    state TEXT NOT NULL,
    {", ".join(f"target_{c} REAL" for c in _POSE)},
    measured_valid INTEGER,
    {", ".join(f"measured_{c} REAL" for c in _POSE)},
    measured_covariance TEXT,
    commands_m TEXT,
    drum_angles_rad TEXT,
    tensions_n TEXT,
    latency_s TEXT
);
CREATE TABLE IF NOT EXISTS events (
    event INTEGER PRIMARY KEY,
    time_utc TEXT NOT NULL,
    cycle INTEGER,
    kind TEXT NOT NULL,
    from_state TEXT,
    to_state TEXT,
    reason TEXT
);
CREATE INDEX IF NOT EXISTS events_time ON events(time_utc);
CREATE TABLE IF NOT EXISTS runs (
    run INTEGER PRIMARY KEY,
    started_utc TEXT NOT NULL,
    first_cycle INTEGER NOT NULL,
    resumed INTEGER NOT NULL,
    provenance TEXT
);
"""
_CYCLE_COLUMNS = (["cycle", "time_utc", "state"] + [f"target_{c}" for c in _POSE] + ["measured_valid"]
                  + [f"measured_{c}" for c in _POSE]
                  + ["measured_covariance", "commands_m", "drum_angles_rad", "tensions_n", "latency_s"])
_INSERT_CYCLE = f"INSERT INTO cycles ({', '.join(_CYCLE_COLUMNS)}) VALUES ({', '.join('?' * len(_CYCLE_COLUMNS))})"
_TRUTH_SCHEMA = f"CREATE TABLE IF NOT EXISTS truth (cycle INTEGER PRIMARY KEY, {', '.join(f'{c} REAL' for c in _POSE)})"
_INSERT_TRUTH = f"INSERT INTO truth (cycle, {', '.join(_POSE)}) VALUES ({', '.join('?' * (1 + len(_POSE)))})"
_INSERT_EVENT = "INSERT INTO events (time_utc, cycle, kind, from_state, to_state, reason) VALUES (?, ?, ?, ?, ?, ?)"
_MODELS_SCHEMA = ("CREATE TABLE IF NOT EXISTS models (model INTEGER PRIMARY KEY, time_utc TEXT NOT NULL, cycle INTEGER, "
                  "kinematics TEXT NOT NULL, towers TEXT NOT NULL, identification TEXT NOT NULL)")
_MODEL_COLUMNS = ("model", "time_utc", "cycle", "kinematics", "towers", "identification")


class TelemetryError(ValueError):
    """A telemetry database that cannot be used (newer schema, not a telemetry database, bad record)."""


@dataclass
class CycleRecord:
    """One cycle. time: timezone-aware; state: the state's name; target_T_W_R, measured_T_W_R: (4, 4)
    poses or None; measured_valid: the pose's verdict (None: no pose this cycle); measured_covariance:
    (6, 6) over (rotation vector, translation) [rad, m] or None; commands_m: (n_cables,) length
    set-points [m]; drum_angles_rad, tensions_n: (n_cables,) where measured, else None [rad], [N];
    latency_s: stage -> latency [s]."""

    time: _dt.datetime
    state: str
    target_T_W_R: np.ndarray | None = None
    measured_T_W_R: np.ndarray | None = None
    measured_valid: bool | None = None
    measured_covariance: np.ndarray | None = None
    commands_m: np.ndarray | None = None
    drum_angles_rad: np.ndarray | None = None
    tensions_n: np.ndarray | None = None
    latency_s: Mapping[str, float] = field(default_factory=dict)


def _utc_text(t: _dt.datetime) -> str:
    if t.tzinfo is None:
        raise TelemetryError(f"telemetry times must be timezone-aware, got {t!r}")
    return t.astimezone(_dt.timezone.utc).isoformat(timespec="microseconds")


def _pose_columns(T, what: str) -> list:
    if T is None:
        return [None] * 7
    T = np.asarray(T, float)
    if T.shape != (4, 4):
        raise TelemetryError(f"{what} must be a (4, 4) pose, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        return [None] * 7  # an invalid pose without numbers (NULL, as no pose)
    return [*map(float, T[:3, 3]), *map(float, quat_xyzw_from_R(T[:3, :3]))]


def _json_array(a, what: str, shape: tuple | None = None):
    if a is None:
        return None
    a = np.asarray(a, float)
    if shape is not None and a.shape != shape:
        raise TelemetryError(f"{what} must have shape {shape}, got {a.shape}")
    # NaN is not JSON: null stands for it
    return json.dumps(np.where(np.isfinite(a), a, None).tolist() if a.size else a.tolist(), allow_nan=False)


def _connect(path, *, readonly: bool) -> sqlite3.Connection:
    if readonly:
        p = Path(path)
        if not p.is_file():
            raise TelemetryError(f"no telemetry database {str(path)!r}")
        con = sqlite3.connect(f"{p.resolve().as_uri()}?mode=ro", uri=True, timeout=10)
    else:
        con = sqlite3.connect(str(path), timeout=10, isolation_level=None)  # transactions by hand
    return con


def _meta(con: sqlite3.Connection, source: str) -> dict[str, str]:
    try:
        return dict(con.execute("SELECT key, value FROM meta").fetchall())
    except sqlite3.DatabaseError as err:
        raise TelemetryError(f"{source}: not a cabletrack telemetry database ({err})") from None


def _check_version(meta: Mapping[str, str], source: str) -> int:
    try:
        v = int(meta["schema_version"])
    except (KeyError, ValueError):
        raise TelemetryError(f"{source}: not a cabletrack telemetry database (no schema_version in its meta "
                             f"table)") from None
    if v > SCHEMA_VERSION:
        raise TelemetryError(f"{source}: written with telemetry schema version {v}, newer than the version "
                             f"{SCHEMA_VERSION} this cabletrack reads; read it with a newer cabletrack")
    return v


def schema_version(path) -> int:
    """The schema version of a telemetry database (raises TelemetryError if it is not one)."""
    con = _connect(path, readonly=True)
    try:
        return _check_version(_meta(con, str(path)), str(path))
    finally:
        con.close()


class TelemetryWriter:
    """Writes cycles and events to a telemetry database (created if absent, appended to if present).

    path: the database file; cables: the names of the cables, the order of the per-cable arrays
    (stored in meta on creation; an existing database must have the same); settings, inputs: what
    the provenance records (:func:`cabletrack.exchange.provenance.provenance`); batch: cycles per
    transaction (1: every cycle is committed as it is written; at most ``batch`` cycles are lost
    to a crash); synchronous: ``"NORMAL"`` (crash-safe) or ``"FULL"`` (also durable against power loss).
    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, path, *, cables: Iterable[str] = (), settings: Mapping | None = None,
                 inputs: Iterable = (), command: str | None = None, batch: int = 1,
                 synchronous: str = "NORMAL"):
        if not isinstance(batch, int) or not 1 <= batch <= 1000:
            raise ValueError(f"batch must be an integer from 1 to 1000 cycles per transaction, got {batch!r}")
        if synchronous not in ("NORMAL", "FULL"):
            raise ValueError(f"synchronous must be 'NORMAL' or 'FULL', got {synchronous!r}")
        self.path, self.batch, self.cables = Path(path), batch, list(cables)
        self._con = _connect(self.path, readonly=False)
        try:
            self._open(settings, inputs, command, synchronous)
        except sqlite3.DatabaseError as err:  # another file under that name: refused, left as it was
            self._con.close()
            raise TelemetryError(f"{self.path}: not a cabletrack telemetry database ({err}); give the run "
                                 f"a new telemetry file or an existing one of cabletrack's") from None
        except BaseException:
            self._con.close()
            raise
        self._pending = 0

    def _open(self, settings, inputs, command, synchronous) -> None:
        con, source = self._con, str(self.path)
        if con.execute("PRAGMA journal_mode=WAL").fetchone()[0].lower() != "wal":
            raise TelemetryError(f"{source}: cannot use write-ahead logging (WAL) here")
        con.execute(f"PRAGMA synchronous={synchronous}")
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        prov = _provenance(command=command, settings=settings, inputs=inputs)
        if tables:
            meta = _meta(con, source)
            v = _check_version(meta, source)
            if v < APPENDS_TO:
                raise TelemetryError(f"{source}: a telemetry database of schema version {v}; this cabletrack "
                                     f"appends to version {SCHEMA_VERSION} only (its readers still read it): give "
                                     f"the run a new telemetry file")
            stored = json.loads(meta.get("cables", "[]"))
            if self.cables and stored != self.cables:
                raise TelemetryError(f"{source}: holds cables {stored}, this run has {self.cables}")
            self.cables = stored
        else:
            con.execute("BEGIN")
            for stmt in _SCHEMA.split(";"):
                if stmt.strip():
                    con.execute(stmt)
            con.executemany("INSERT INTO meta (key, value) VALUES (?, ?)", [
                ("schema_version", str(SCHEMA_VERSION)), ("created_utc", prov["created_utc"]),
                ("provenance", json.dumps(prov)), ("cables", json.dumps(self.cables))])
            con.execute("COMMIT")
        row = con.execute("SELECT MAX(cycle) FROM cycles").fetchone()
        self.next_cycle = 0 if row[0] is None else int(row[0]) + 1
        self.resumed = self.next_cycle > 0  # the database holds cycles of an earlier run
        con.execute("BEGIN")
        self.run = int(con.execute("SELECT COALESCE(MAX(run) + 1, 0) FROM runs").fetchone()[0])
        con.execute("INSERT INTO runs (run, started_utc, first_cycle, resumed, provenance) VALUES (?, ?, ?, ?, ?)",
                    (self.run, prov["created_utc"], self.next_cycle, int(self.resumed), json.dumps(prov)))
        con.execute("COMMIT")

    def _begin(self) -> None:
        if not self._con.in_transaction:
            self._con.execute("BEGIN")

    def _row(self, rec: CycleRecord, cycle: int) -> list:
        n = len(self.cables) if self.cables else None
        per_cable = lambda a, what: _json_array(a, what, None if n is None else (n,))  # noqa: E731
        valid = None if rec.measured_valid is None else int(bool(rec.measured_valid))
        lat = {str(k): float(v) for k, v in dict(rec.latency_s).items()}
        if not all(math.isfinite(v) and v >= 0 for v in lat.values()):
            raise TelemetryError(f"latencies must be finite and >= 0 [s], got {lat}")
        return [cycle, _utc_text(rec.time), str(rec.state), *_pose_columns(rec.target_T_W_R, "target_T_W_R"),
                valid, *_pose_columns(rec.measured_T_W_R, "measured_T_W_R"),
                _json_array(rec.measured_covariance, "measured_covariance", (6, 6)),
                per_cable(rec.commands_m, "commands_m"), per_cable(rec.drum_angles_rad, "drum_angles_rad"),
                per_cable(rec.tensions_n, "tensions_n"), json.dumps(lat)]

    def write_cycle(self, rec: CycleRecord) -> int:
        """Write one cycle; returns its number. Committed at once when ``batch`` is 1, else when the
        batch is full (or at :meth:`flush` / :meth:`close`)."""
        cycle = self.next_cycle
        row = self._row(rec, cycle)  # checked before the transaction is touched
        self._begin()
        self._con.execute(_INSERT_CYCLE, row)
        self.next_cycle += 1
        self._pending += 1
        if self._pending >= self.batch:
            self.flush()
        return cycle

    def write_event(self, event: Event, *, cycle: int | None = None) -> None:
        """Write one event (committed with the current batch; at once when ``batch`` is 1)."""
        self._begin()
        self._con.execute(_INSERT_EVENT, (_utc_text(event.time), cycle, event.kind, event.from_state,
                                          event.to_state, event.reason))
        self._pending += 1
        if self._pending >= self.batch:
            self.flush()

    def write_truth(self, cycle: int, T_W_R) -> None:
        """The twin's true receiver pose T_W_R (4, 4) at ``cycle`` (twin runs only; the optional
        ``truth`` table, which readers of a plant's telemetry never need, is created on first use).
        Committed with the current batch."""
        row = [int(cycle), *_pose_columns(T_W_R, "true T_W_R")]
        self._begin()
        self._con.execute(_TRUTH_SCHEMA)
        self._con.execute(_INSERT_TRUTH, row)

    def write_model(self, time: _dt.datetime, cycle: int, kinematics: str, towers: str, identification) -> None:
        """An identified model the controller took at ``cycle`` (its cdpr.identify Identification; the
        optional ``models`` table is created on first use). Committed with the current batch."""
        text = json.dumps(identification.to_record(), allow_nan=False)
        self._begin()
        self._con.execute(_MODELS_SCHEMA)
        self._con.execute("INSERT INTO models (time_utc, cycle, kinematics, towers, identification) VALUES (?, ?, ?, ?, ?)",
                          (_utc_text(time), int(cycle), str(kinematics), str(towers), text))

    def last_model(self) -> dict | None:
        """The last committed model (as :func:`read_models`' rows), or None when none was identified."""
        if not _has_table(self._con, "models"):
            return None
        row = self._con.execute(f"SELECT {', '.join(_MODEL_COLUMNS)} FROM models ORDER BY model DESC LIMIT 1").fetchone()
        return None if row is None else _model_row(row)

    def flush(self) -> None:
        """Commit what is written."""
        if self._con.in_transaction:
            self._con.execute("COMMIT")
        self._pending = 0

    def last_cycle(self) -> dict | None:
        """The last committed cycle as a dict of its columns (decoded as :func:`read_cycles` does:
        ``time_utc`` a timezone-aware datetime), or None in an empty database: where a restart resumes from."""
        cur = self._con.execute(f"SELECT {', '.join(_CYCLE_COLUMNS)} FROM cycles ORDER BY cycle DESC LIMIT 1")
        row = cur.fetchone()
        if row is None:
            return None
        out = _decode(dict(zip(_CYCLE_COLUMNS, row)))
        out["time_utc"] = _dt.datetime.fromisoformat(out["time_utc"])
        return out

    def event(self, event: Event, *, cycle: int | None = None) -> None:
        """Write one event and commit it at once (a restart, a shutdown: outside the cycles' batches)."""
        self.write_event(event, cycle=cycle)
        self.flush()

    def close(self) -> None:
        """Commit and close (a WAL checkpoint folds the log into the database)."""
        if self._con is None:
            return
        try:
            self.flush()
            self._con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        finally:
            self._con.close()
            self._con = None

    def __enter__(self) -> "TelemetryWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _array(text):
    if not isinstance(text, str):  # NULL (pandas may give NaN for it)
        return None
    return np.array(json.loads(text), dtype=float)  # null (NaN written) reads back as NaN


def _decode(row: dict) -> dict:
    for k in ("measured_covariance", "commands_m", "drum_angles_rad", "tensions_n"):
        row[k] = _array(row[k])
    row["latency_s"] = json.loads(row["latency_s"]) if row["latency_s"] else {}
    if row["measured_valid"] is not None:
        row["measured_valid"] = bool(row["measured_valid"])
    return row


def read_meta(path) -> dict:
    """The meta table: schema_version (int), created_utc (str), provenance (dict), cables (list)."""
    con = _connect(path, readonly=True)
    try:
        meta = _meta(con, str(path))
    finally:
        con.close()
    out: dict = dict(meta)
    out["schema_version"] = _check_version(meta, str(path))
    for k in ("provenance", "cables"):
        if k in out:
            out[k] = json.loads(out[k])
    return out


def _read_table(path, sql: str):
    import pandas as pd  # the writer (in the cycle's process) does not need pandas

    con = _connect(path, readonly=True)
    try:
        _check_version(_meta(con, str(path)), str(path))
        df = pd.read_sql_query(sql, con)
    finally:
        con.close()
    df["time_utc"] = pd.to_datetime(df["time_utc"], utc=True, format="ISO8601")
    return df


def read_cycles(path):
    """The cycles as a pandas DataFrame, one row per cycle in order, with the columns of the schema:
    ``time_utc`` as UTC datetimes, the JSON columns as numpy arrays (``measured_covariance`` (6, 6),
    the per-cable ones (n_cables,); None where not recorded) and ``latency_s`` as dicts.
    Refuses (TelemetryError) a database of a newer schema."""
    df = _read_table(path, f"SELECT {', '.join(_CYCLE_COLUMNS)} FROM cycles ORDER BY cycle")
    for k in ("measured_covariance", "commands_m", "drum_angles_rad", "tensions_n"):
        df[k] = [_array(v) for v in df[k]]
    df["latency_s"] = [json.loads(v) if isinstance(v, str) else {} for v in df["latency_s"]]
    df["measured_valid"] = df["measured_valid"].astype("boolean")
    return df


def read_events(path):
    """The events as a pandas DataFrame in order (event, time_utc, cycle, kind, from_state, to_state,
    reason). Refuses (TelemetryError) a database of a newer schema."""
    df = _read_table(path, "SELECT event, time_utc, cycle, kind, from_state, to_state, reason FROM events "
                           "ORDER BY event")
    df["cycle"] = df["cycle"].astype("Int64")
    return df


def read_truth(path):
    """The twin's true poses as a pandas DataFrame (cycle, x_m .. z_m, qx .. qw), one row per cycle
    in order, or None when the database has no truth table (not a twin run)."""
    import pandas as pd

    con = _connect(path, readonly=True)
    try:
        _check_version(_meta(con, str(path)), str(path))
        if not _has_table(con, "truth"):
            return None
        return pd.read_sql_query(f"SELECT cycle, {', '.join(_POSE)} FROM truth ORDER BY cycle", con)
    finally:
        con.close()


def _has_table(con, name: str) -> bool:
    return con.execute("SELECT name FROM sqlite_master WHERE type='table' AND name=?", (name,)).fetchone() is not None


def _model_row(row) -> dict:
    d = dict(zip(_MODEL_COLUMNS, row))
    d["time_utc"] = _dt.datetime.fromisoformat(d["time_utc"])
    d["identification"] = json.loads(d["identification"])
    return d


def read_models(path) -> list[dict]:
    """The identified models the controller took, in order: dicts of model, time_utc (aware), cycle,
    kinematics, towers and identification (the record: ``Identification.from_record`` rebuilds it);
    empty when the run had no online identification."""
    con = _connect(path, readonly=True)
    try:
        _check_version(_meta(con, str(path)), str(path))
        if not _has_table(con, "models"):
            return []
        return [_model_row(r) for r in con.execute(f"SELECT {', '.join(_MODEL_COLUMNS)} FROM models ORDER BY model")]
    finally:
        con.close()


def read_runs(path):
    """The starts of the service on this database as a pandas DataFrame (run, started_utc,
    first_cycle, resumed, provenance as dicts), in order. A version-1 database (before restarts
    were recorded) gives one run from cycle 0 with the database's own provenance."""
    import pandas as pd

    con = _connect(path, readonly=True)
    try:
        meta = _meta(con, str(path))
        if _check_version(meta, str(path)) < 2:
            prov = json.loads(meta.get("provenance", "{}"))
            return pd.DataFrame({"run": [0], "started_utc": [meta.get("created_utc")], "first_cycle": [0],
                                 "resumed": [False], "provenance": [prov]})
        df = pd.read_sql_query("SELECT run, started_utc, first_cycle, resumed, provenance FROM runs ORDER BY run", con)
    finally:
        con.close()
    df["resumed"] = df["resumed"].astype(bool)
    df["provenance"] = [json.loads(v) if isinstance(v, str) else {} for v in df["provenance"]]
    return df


_COV_AXES = ("rx", "ry", "rz", "x", "y", "z")


def flat_tables(path) -> dict:
    """The database as flat tables for other tools (``cabletrack telemetry export``): a dict of pandas
    DataFrames ``cycles``, ``events``, ``runs`` with one scalar per cell. In ``cycles`` the per-cable
    arrays become one column per cable (``commands_m.<cable>``, ``drum_angles_rad.<cable>``,
    ``tensions_n.<cable>``), the covariance its 21 upper-triangle entries
    (``measured_covariance.<a>.<b>``, a, b in rx ry rz x y z: rotation vector [rad], translation [m]),
    the latencies one column per stage (``latency_s.<stage>``), and a twin run's truth its columns
    (``true_x_m`` .. ``true_qw``: the true pose at the cycle's time, before its command acted). With
    online identification, ``models`` too: one row per model taken (time, cycle, cable and tower
    models, rms_mm, ``estimate.<parameter>`` and ``sigma.<parameter>`` in the parameters' units)."""
    import pandas as pd

    meta = read_meta(path)
    df = read_cycles(path)
    cables = list(meta.get("cables") or [])
    n = len(df)
    cols: dict = {c: df[c] for c in _CYCLE_COLUMNS if c not in ("measured_covariance", "commands_m",
                                                                   "drum_angles_rad", "tensions_n", "latency_s")}
    for k in ("commands_m", "drum_angles_rad", "tensions_n"):
        names = cables or [str(i) for i in range(max((len(a) for a in df[k] if a is not None), default=0))]
        m = np.full((n, len(names)), np.nan)
        for i, a in enumerate(df[k]):
            if a is not None:
                m[i, :len(a)] = a[:len(names)]
        for j, c in enumerate(names):
            cols[f"{k}.{c}"] = m[:, j]
    cov = np.full((n, 6, 6), np.nan)
    for i, a in enumerate(df["measured_covariance"]):
        if a is not None:
            cov[i] = a
    for a in range(6):
        for b in range(a, 6):
            cols[f"measured_covariance.{_COV_AXES[a]}.{_COV_AXES[b]}"] = cov[:, a, b]
    stages = list(dict.fromkeys(s for d in df["latency_s"] for s in d))
    for st in stages:
        cols[f"latency_s.{st}"] = np.array([d.get(st, np.nan) for d in df["latency_s"]], float)
    cycles = pd.DataFrame(cols)
    truth = read_truth(path)
    if truth is not None:
        cycles = cycles.merge(truth.rename(columns={c: f"true_{c}" for c in _POSE}), on="cycle", how="left")
    runs = read_runs(path)
    runs["provenance"] = [json.dumps(p) for p in runs["provenance"]]
    out = {"cycles": cycles, "events": read_events(path), "runs": runs}
    models = read_models(path)
    if models:  # one row per identified model taken, a column per parameter's estimate and sigma
        rows = []
        for m in models:
            rec = m["identification"]
            row = {k: m[k] for k in ("model", "time_utc", "cycle", "kinematics", "towers")}
            row["rms_mm"] = (rec.get("info") or {}).get("rms_mm")
            row.update({f"estimate.{n}": v for n, v in zip(rec["names"], rec["estimate"])})
            row.update({f"sigma.{n}": v for n, v in zip(rec["names"], rec["sigma"])})
            rows.append(row)
        out["models"] = pd.DataFrame(rows)
    return out
