"""A campaign's results on disk: one row per case, appended and flushed as each case finishes.

``results.jsonl`` (one JSON object a line, typed: what a resumed campaign reads back) and ``results.csv`` (the
same rows as a table: floats in Python's shortest repr, booleans ``True``/``False``, None empty, the overrides as
JSON) are written together. A campaign killed while writing leaves at most a partial last line: reading back
drops a line that is not a whole JSON object and rewrites both files from the rows that are, so that the rows
appended next start on lines of their own. ``results.parquet`` is written at the end when ``pyarrow`` is
importable (optional).
"""
from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

from auv.config.validate import ConfigError

__all__ = ["ResultStore", "JSONL", "CSV", "PARQUET"]

JSONL, CSV, PARQUET = "results.jsonl", "results.csv", "results.parquet"


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (dict, list)):
        return json.dumps(v, sort_keys=True, separators=(",", ":"))
    return repr(v) if isinstance(v, float) else str(v)


def _lock(directory: Path):
    """An exclusive lock on ``directory/.lock`` for this store's life (None where ``fcntl`` is missing): two
    campaigns appending to the same files would interleave their rows."""
    try:
        import fcntl
    except ImportError:
        return None
    f = open(directory / ".lock", "a")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise ConfigError(f"{directory}: another campaign is writing its results here (wait for it, or give "
                          "another --out)") from None
    return f


class ResultStore:
    """The results files of one output directory (created if missing).

    Parameters
    ----------
    out_dir : the campaign's output directory.
    columns : the columns of a row in order (``key``, configuration, metrics); a row read back with other
        columns (an earlier spec) keeps them, appended after these.
    """

    def __init__(self, out_dir: Path, columns: list[str]):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._lock = _lock(self.dir)
        self.columns = list(columns)
        self.rows: list[dict] = []  # every row in the files, oldest first
        self.dropped = 0  # lines read back that were not whole rows
        self._read()
        for r in self.rows:
            for k in r:
                if k not in self.columns:
                    self.columns.append(k)
        self._rewrite()
        self._jsonl = open(self.dir / JSONL, "a", encoding="utf-8")
        self._csv = open(self.dir / CSV, "a", encoding="utf-8", newline="")

    def _read(self) -> None:
        p = self.dir / JSONL
        if not p.exists():
            return
        with open(p, encoding="utf-8") as f:
            for line in f:
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    self.dropped += 1
                    continue
                if isinstance(row, dict) and isinstance(row.get("key"), str):
                    self.rows.append(row)
                else:
                    self.dropped += 1

    def _csv_text(self, rows: list[dict], header: bool) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        if header:
            w.writerow(self.columns)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in self.columns])
        return buf.getvalue()

    def _rewrite(self) -> None:
        """Both files from :attr:`rows` (write a temporary file, then rename: never half a file)."""
        for name, text in ((JSONL, "".join(json.dumps(r, allow_nan=False) + "\n" for r in self.rows)),
                           (CSV, self._csv_text(self.rows, header=True))):
            tmp = self.dir / (name + ".tmp")
            with open(tmp, "w", encoding="utf-8", newline="") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.dir / name)

    def latest(self) -> dict[str, dict]:
        """Key → the newest row read back for it (a case run twice, e.g. with ``--only``, keeps its last row)."""
        return {r["key"]: r for r in self.rows}

    def append(self, row: dict) -> None:
        """Append one row to both files and flush them (a kill after this keeps the row)."""
        self.rows.append(row)
        self._jsonl.write(json.dumps(row, allow_nan=False) + "\n")
        self._jsonl.flush()
        self._csv.write(self._csv_text([row], header=False))
        self._csv.flush()

    def write_parquet(self) -> Path | None:
        """``results.parquet`` of every row when pyarrow is importable (None when it is not)."""
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            return None
        cols = {c: [(_cell(r.get(c)) if isinstance(r.get(c), (dict, list)) else r.get(c)) for r in self.rows]
                for c in self.columns}
        path = self.dir / PARQUET
        pq.write_table(pa.table(cols), path)
        return path

    def close(self) -> None:
        self._jsonl.close()
        self._csv.close()
        if self._lock is not None:
            self._lock.close()  # releases the lock
