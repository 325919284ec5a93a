"""Crash-safe CSV time series of scalar quantities (tip position, flow rate, step size ...).

Optional comment lines ``# key=value`` first (the run id of a scene run: pandas reads the
file with ``read_csv(path, comment="#")``, numpy with ``genfromtxt(path, delimiter=",",
names=True, skip_header=K)``), then one header line with the column names, then one line per
:meth:`TimeSeriesWriter.append`. Every line is flushed and ``os.fsync``-ed when written, so a crash loses at most the line
being written (a torn last line is ignored by :func:`read_timeseries` and dropped on
resume). Floats are written with ``repr`` (the shortest decimal string that round-trips,
at most 17 significant digits), so :func:`read_timeseries` returns bit-identical values;
integers are written as integers and read back as ``int64``.

Example:
    >>> with TimeSeriesWriter("out/series.csv", ["t", "dt", "Q", "tip_x", "tip_y"]) as w:
    ...     w.append({"t": 0.0, "dt": 1e-3, "Q": 0.0, "tip_x": 0.5, "tip_y": 1.0})
    >>> data = read_timeseries("out/series.csv")   # {"t": array([...]), ...}
    >>> read_timeseries_meta("out/series.csv")     # {} (or {"run_id": "..."} if written)
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

__all__ = ["TimeSeriesWriter", "read_timeseries", "read_timeseries_meta"]

_INT = re.compile(r"[+-]?\d+\Z")
_RESUME_RTOL = 1e-14


def _format(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    raise TypeError(f"time series values must be numbers, got {type(value).__name__}")


def _split_lines(data: bytes):
    """Complete lines of ``data`` as (text, end offset); a torn last line is left out."""
    out, pos = [], 0
    while True:
        end = data.find(b"\n", pos)
        if end < 0:
            return out
        out.append((data[pos:end].decode("ascii").rstrip("\r"), end + 1))
        pos = end + 1


def _split_meta(lines):
    """``(meta dict, remaining lines)``: the leading ``# key=value`` lines taken off."""
    meta, k = {}, 0
    while k < len(lines) and lines[k][0].startswith("#"):
        key, _, value = lines[k][0][1:].partition("=")
        meta[key.strip()] = value.strip()
        k += 1
    return meta, lines[k:]


def _meta_text(meta: dict | None) -> str:
    out = ""
    for k, v in (meta or {}).items():
        k, v = str(k), str(v)
        if (not k or k != k.strip() or "=" in k or any(c in k + v for c in "\r\n")
                or not (k + v).isascii()):
            raise ValueError(f"invalid time series meta entry {k!r}: {v!r} (ASCII, one line, "
                             "a key without '=')")
        out += f"# {k}={v}\n"
    return out


class TimeSeriesWriter:
    """Append rows of numbers to a CSV file, durably.

    Args:
        path: the CSV file (parent folders are created).
        columns: column names (no commas, quotes or line breaks; unique).
        comm: mpi4py communicator, or None (serial). Only rank 0 touches the file; the
            other ranks validate the rows and do nothing else, so every rank may call
            :meth:`append` with the same (replicated) values. The constructor is collective
            (errors found on rank 0 are raised on all ranks).
        resume_from: None starts a new file (an existing one is overwritten). A time
            ``t_checkpoint`` reopens an existing file written with the same columns (else
            ``ValueError``; a missing file is ``FileNotFoundError``), keeps the rows up to
            the first one with ``t > t_checkpoint (1 + 1e-14)`` and truncates that row and
            everything after it (rows written after the checkpoint by the crashed run,
            and any torn last line), then appends after the kept rows.
        time_column: name of the time column used by ``resume_from``.
        meta: ``{key: value}`` written as ``# key=value`` lines before the header of a new
            file (ASCII; no line breaks, no ``=`` in keys); a resumed file keeps its own.
    """

    def __init__(self, path: str | Path, columns, comm=None, resume_from: float | None = None,
                 time_column: str = "t", meta: dict | None = None):
        self.path = Path(path)
        self.columns = [str(c) for c in columns]
        self.comm = comm
        self.time_column = time_column
        self._meta = _meta_text(meta)
        self._file = None
        self.rows_kept = 0  # rows kept from an existing file by resume_from
        if not self.columns:
            raise ValueError("a time series needs at least one column")
        for c in self.columns:
            if not c or any(ch in c for ch in ',"\r\n') or c != c.strip():
                raise ValueError(f"invalid column name {c!r}")
        if len(set(self.columns)) != len(self.columns):
            raise ValueError(f"duplicate column names in {self.columns}")
        if resume_from is not None and time_column not in self.columns:
            raise ValueError(f"resume_from needs the time column {time_column!r}")
        self._rank = 0 if comm is None else comm.rank
        err = None
        if self._rank == 0:
            try:
                self._open(resume_from)
            except Exception as e:  # re-raised on every rank below
                err = e
        if comm is not None and comm.size > 1:
            err = comm.bcast(err, root=0)
            self.rows_kept = comm.bcast(self.rows_kept, root=0)
        if err is not None:
            raise err

    # -- file handling (rank 0 only)
    def _open(self, resume_from):
        header = ",".join(self.columns) + "\n"
        if resume_from is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "w", encoding="ascii", newline="")
            self._write(self._meta + header)
            return
        if not self.path.exists():
            raise FileNotFoundError(f"cannot resume: {self.path} does not exist")
        data = self.path.read_bytes()
        lines = _split_meta(_split_lines(data))[1]
        if not lines or lines[0][0].split(",") != self.columns:
            found = lines[0][0] if lines else "(no header)"
            raise ValueError(f"cannot resume {self.path}: header {found!r} does not match "
                             f"the columns {','.join(self.columns)!r}")
        tmax = float(resume_from) + _RESUME_RTOL * abs(float(resume_from))
        it = self.columns.index(self.time_column)
        keep_end, kept = lines[0][1], 0
        for text, end in lines[1:]:
            fields = text.split(",")
            if len(fields) != len(self.columns):
                break
            try:
                tk = float(fields[it])
            except ValueError:
                break
            if not tk <= tmax:
                break
            keep_end, kept = end, kept + 1
        self.rows_kept = kept
        self._file = open(self.path, "r+", encoding="ascii", newline="")
        self._file.truncate(keep_end)
        self._file.seek(keep_end)
        self._file.flush()
        os.fsync(self._file.fileno())

    def _write(self, text: str):
        self._file.write(text)
        self._file.flush()
        os.fsync(self._file.fileno())

    # -- public
    def append(self, row: dict) -> None:
        """Write one row (a value for every column, no other keys); durable on return."""
        if set(row) != set(self.columns):
            missing = [c for c in self.columns if c not in row]
            extra = [k for k in row if k not in self.columns]
            raise ValueError(f"row keys do not match the columns: missing {missing}, "
                             f"unknown {extra}")
        line = ",".join(_format(row[c]) for c in self.columns) + "\n"
        if self._rank != 0:
            return
        if self._file is None:
            raise ValueError(f"{self.path} is closed")
        self._write(line)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def read_timeseries(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a CSV written by :class:`TimeSeriesWriter`, as ``{name: array}``.

    Floats come back bit-exact (``float64``); a column whose every entry is an integer
    literal comes back as ``int64``. A torn last line (crash while writing) is ignored, and
    so are the leading ``# key=value`` lines (:func:`read_timeseries_meta`).
    Serial: call it on one rank (or on every rank of a shared file system).
    """
    lines = _split_meta(_split_lines(Path(path).read_bytes()))[1]
    if not lines:
        raise ValueError(f"{path}: no header line")
    columns = lines[0][0].split(",")
    rows = [text.split(",") for text, _ in lines[1:] if text]
    ncol = len(columns)
    for k, r in enumerate(rows):
        if len(r) != ncol:
            raise ValueError(f"{path}: line {k + 2} has {len(r)} fields, expected {ncol}")
    out = {}
    for j, name in enumerate(columns):
        col = [r[j] for r in rows]
        if col and all(_INT.match(v) for v in col):
            out[name] = np.array([int(v) for v in col], dtype=np.int64)
        else:
            out[name] = np.array([float(v) for v in col], dtype=float)
    return out


def read_timeseries_meta(path: str | Path) -> dict[str, str]:
    """The ``# key=value`` lines before the header of a CSV written by
    :class:`TimeSeriesWriter` (``{}`` if it has none, e.g. one written before they existed)."""
    with open(path, "rb") as fh:
        head = []
        for raw in fh:
            if not raw.startswith(b"#"):
                break
            head.append(raw)
    return _split_meta(_split_lines(b"".join(head)))[0]
