"""Segmented append-only files: the newest records in a plain file, older ones sealed and compressed (xz).

A long run writes three append-only streams (the tlog and the two cycle journals,
:mod:`autopilot.logs`). Each is written to its *live* file (``mavlink.tlog``,
``cycles.npy``, ``cycle_times.npy``), plain, so that it is always readable by the
usual tools and a kill loses at most the last flush. When a live file reaches a
size (:data:`SEGMENT_BYTES`) the writer *seals* it: renames it to the next
numbered segment (``mavlink.000001.tlog``, ``cycles.000001.npy``, …) and starts a
new live file. A background thread (:class:`Compressor`, lowest CPU priority)
compresses each sealed segment to ``NAME.xz`` (written beside it, then renamed:
never half-written) and only then removes the plain segment. So at every instant
each record is in exactly one of: a ``.xz`` segment, a plain segment (sealed, not
yet compressed, or both while the rename happens: the ``.xz`` wins), or the live
file. The compression itself runs in a short-lived child process (``python -c``, at
the lowest CPU priority, started from the background thread): the encoder's few MB
are returned to the system when it exits, instead of staying in a thread's malloc
arena of the autopilot (measured: a 2.5 MB step of the autopilot's resident memory
at the first segment of the tlog otherwise).

Order: segments by number, then the live file (:func:`segment_paths`).
``xz -dc mavlink.000001.tlog.xz`` (or Python's :mod:`lzma`) reads a segment.

Compression: LZMA2 (xz) at preset 6 with a 256 KiB dictionary (segments are a
few MiB; a larger dictionary finds nothing more in MAVLink telemetry and would
cost tens of MB of memory while compressing). Measured on a 2 MiB segment of
bluerov-helix's tlog: 0.41 of the plain size (gzip -6: 0.52), about 1 s of one
core's time per segment (per minute of flight at 100 Hz).
"""
from __future__ import annotations

import lzma
import os
import queue
import re
import subprocess
import sys
import threading
from pathlib import Path

__all__ = ["SEGMENT_BYTES", "JOURNAL_SEGMENT_BYTES", "XZ_FILTERS", "segment_name", "segment_paths", "read_segment",
           "next_segment_number", "compress_file", "Compressor", "remove_segments"]

SEGMENT_BYTES = 2 << 20
"""A live tlog is sealed once it holds at least this many bytes (2 MiB: about a minute at 100 Hz)."""
JOURNAL_SEGMENT_BYTES = 256 << 10
"""A live cycle journal is sealed at this size (256 KiB: a few minutes of decimated rows or of every cycle's times;
so that little of a long run sits uncompressed); the rows of the head of the log at :data:`SEGMENT_BYTES`."""

XZ_FILTERS = [{"id": lzma.FILTER_LZMA2, "preset": 6, "dict_size": 1 << 18, "mf": lzma.MF_HC4}]
"""The xz settings of every compressed segment (see the module docstring)."""


def segment_name(live: Path, k: int) -> Path:
    """The path of segment ``k`` (1, 2, …) of the live file ``live``: ``mavlink.tlog`` → ``mavlink.000001.tlog``."""
    return live.with_name(f"{live.stem}.{k:06d}{live.suffix}")


def _pattern(live: Path) -> re.Pattern:
    return re.compile(re.escape(live.stem) + r"\.(\d{6,})" + re.escape(live.suffix) + r"(\.xz)?$")


def segment_paths(live: str | Path) -> list[Path]:
    """The sealed segments of ``live`` in order (per number, the ``.xz`` if complete, else the plain file),
    then ``live`` itself if it exists."""
    live = Path(live)
    found: dict[int, dict[bool, Path]] = {}
    pat = _pattern(live)
    if live.parent.is_dir():
        for p in live.parent.iterdir():
            m = pat.match(p.name)
            if m:
                found.setdefault(int(m.group(1)), {})[m.group(2) is not None] = p
    out = [v.get(True) or v[False] for _, v in sorted(found.items())]
    if live.is_file():
        out.append(live)
    return out


def next_segment_number(live: Path) -> int:
    """One more than the highest segment number of ``live`` on disk (1 if none)."""
    pat = _pattern(live)
    ks = [int(m.group(1)) for p in live.parent.iterdir() if (m := pat.match(p.name))] if live.parent.is_dir() else []
    return max(ks, default=0) + 1


def read_segment(path: Path) -> bytes:
    """The plain bytes of a segment (decompressed if it is ``.xz``)."""
    data = path.read_bytes()
    return lzma.decompress(data) if path.suffix == ".xz" else data


def remove_segments(live: Path) -> None:
    """Remove every sealed segment of ``live`` (plain and ``.xz``; not ``live`` itself)."""
    pat = _pattern(live)
    for p in list(live.parent.iterdir()):
        if pat.match(p.name) or (p.name.endswith(".xz.tmp") and pat.match(p.name[:-4])):
            p.unlink(missing_ok=True)


def _compress_here(path: str) -> None:
    """The compression (see :func:`compress_file`), in this process."""
    tmp, out = path + ".xz.tmp", path + ".xz"
    comp = lzma.LZMACompressor(format=lzma.FORMAT_XZ, filters=XZ_FILTERS)
    with open(path, "rb") as src, open(tmp, "wb") as dst:
        while chunk := src.read(1 << 16):
            dst.write(comp.compress(chunk))
        dst.write(comp.flush())
        dst.flush()
        os.fsync(dst.fileno())
    os.replace(tmp, out)
    os.unlink(path)


_ROOT = str(Path(__file__).resolve().parents[2])
_CHILD = ("import os, sys\n"
          "try:\n    os.nice(19)\nexcept OSError:\n    pass\n"
          f"sys.path.insert(0, {_ROOT!r})\n"
          "from autopilot.logs.segments import _compress_here\n"
          "_compress_here(sys.argv[1])\n")


def compress_file(path: Path, in_process: bool = False) -> Path:
    """``path`` → ``path.xz`` (via a temporary file and a rename), then remove ``path``; the new path.

    In a child process (see the module docstring) unless ``in_process`` or the child cannot be started.
    """
    path = Path(path)
    if not in_process:
        try:
            r = subprocess.run([sys.executable, "-c", _CHILD, str(path)], stdin=subprocess.DEVNULL,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=600)
        except (OSError, subprocess.SubprocessError):
            r = None
        if r is not None:
            if r.returncode != 0:
                raise OSError(f"compressing {path.name}: {r.stderr.decode(errors='replace').strip()[-300:]}")
            return path.with_name(path.name + ".xz")
    _compress_here(str(path))
    return path.with_name(path.name + ".xz")


class Compressor:
    """Compresses sealed segments in one background thread at the lowest CPU priority (see the module docstring).

    :meth:`submit` queues a file; :meth:`wait` returns once every queued file is compressed; :meth:`close`
    also ends the thread. Errors are kept in :attr:`errors` (the plain segment then stays, still readable).
    """

    def __init__(self):
        self._q: queue.Queue = queue.Queue()
        self._thread: threading.Thread | None = None
        self.errors: list[str] = []
        self.done = 0

    def submit(self, path: Path) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name="segment-compressor", daemon=True)
            self._thread.start()
        self._q.put(Path(path))

    def _work(self) -> None:
        try:  # Linux: a thread's nice value is its own (the loop thread keeps its priority); the child inherits it
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        except (OSError, AttributeError):
            pass
        while True:
            p = self._q.get()
            try:
                if p is None:
                    return
                compress_file(p)
                self.done += 1
            except OSError as exc:
                self.errors.append(f"{p}: {exc}")
            finally:
                self._q.task_done()

    def wait(self) -> None:
        if self._thread is not None:
            self._q.join()

    def close(self) -> None:
        if self._thread is not None:
            self._q.put(None)
            self._thread.join()
            self._thread = None
