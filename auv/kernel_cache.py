"""Numba's on-disk cache, kept honest across files.

numba keys a cached compiled function on its own source file only (its modification time and size): a kernel
that calls kernels of another file keeps running the old callee after that file changes, until its own file
changes or its cache is cleared. :func:`refresh` fixes that for the kernels that call across files (the plant's
period over the rigid body, the delay predictor, the offline simulator's fused loop): it hashes every source
file the caller's machine code depends on and, when the hash is not the one recorded beside the cache, flushes
the caller's cache index (numba then compiles it again, once) and records the new hash.

It reads two attributes of numba's dispatcher (``_cache``, its ``_cache_path``) and calls the cache's
``flush()``; if a numba version lacks them, nothing is flushed and :func:`refresh` returns False (the cost is a
stale kernel after an edit of a callee, never a wrong result on an unedited checkout).
"""
from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["refresh", "sources_hash"]


def sources_hash(sources) -> str:
    """SHA-256 of the files' contents, in the order given (hex)."""
    h = hashlib.sha256()
    for p in sources:
        h.update(Path(p).read_bytes())
    return h.hexdigest()


def refresh(dispatchers, sources) -> bool:
    """Flush the disk cache of each numba ``dispatcher`` whose recorded dependency hash differs from that of
    ``sources`` (the files its compiled code depends on, its own included); True if every cache could be checked."""
    digest = sources_hash(sources)
    ok = True
    for d in dispatchers:
        cache = getattr(d, "_cache", None)
        path = getattr(cache, "_cache_path", None)
        if path is None or not hasattr(cache, "flush"):
            ok = False
            continue
        stamp = Path(path) / f"{d.py_func.__module__}.{d.py_func.__qualname__}.deps"
        try:
            if stamp.exists() and stamp.read_text() == digest:
                continue
            cache.flush()
            stamp.parent.mkdir(parents=True, exist_ok=True)
            stamp.write_text(digest)
        except OSError:  # a read-only cache directory: numba falls back to compiling in memory anyway
            ok = False
    return ok
