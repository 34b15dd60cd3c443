"""Small typed readers for TOML tables: every error names the file, the field and the fix."""
from __future__ import annotations

import math
from typing import Any


class ConfigError(ValueError):
    """A configuration file is missing a field or has a value out of range.

    The message reads ``<file>: <field>: <problem> (<allowed>)``.
    """


_MISSING = object()


class Table:
    """A view of one TOML table that knows where it came from (for error messages)."""

    def __init__(self, data: dict[str, Any], source: str, prefix: str = ""):
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: {prefix or '<root>'}: expected a table, got {type(data).__name__}")
        self.data = data
        self.source = source
        self.prefix = prefix
        self._used: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str, msg: str) -> ConfigError:
        return ConfigError(f"{self.source}: {self._name(key)}: {msg}")

    def has(self, key: str) -> bool:
        return key in self.data

    def sub(self, key: str, required: bool = False) -> "Table":
        self._used.add(key)
        if key not in self.data:
            if required:
                raise self.error(key, "missing table")
            return Table({}, self.source, self._name(key))
        return Table(self.data[key], self.source, self._name(key))

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self._used.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise self.error(key, "missing (required)")
            return default
        return self.data[key]

    def float(self, key: str, default: Any = _MISSING, lo: float | None = None, hi: float | None = None,
              lo_open: bool = False) -> float:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(key, f"expected a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.error(key, f"must be finite, got {v!r}")
        rng = _range_text(lo, hi, lo_open)
        if lo is not None and (v < lo or (lo_open and v <= lo)):
            raise self.error(key, f"{v!r} out of range ({rng})")
        if hi is not None and v > hi:
            raise self.error(key, f"{v!r} out of range ({rng})")
        return v

    def int(self, key: str, default: Any = _MISSING, lo: int | None = None, hi: int | None = None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"expected an integer, got {v!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.error(key, f"{v!r} out of range ({_range_text(lo, hi, False)})")
        return v

    def str(self, key: str, default: Any = _MISSING, choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.error(key, f"expected a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.error(key, f"{v!r} not one of {', '.join(choices)}")
        return v

    def bool(self, key: str, default: Any = _MISSING) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.error(key, f"expected true or false, got {v!r}")
        return v

    def vector(self, key: str, n: int, default: Any = _MISSING, lo: float | None = None,
               hi: float | None = None) -> tuple[float, ...]:
        v = self.raw(key, default)
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise self.error(key, f"expected a list of {n} numbers, got {v!r}")
        out = []
        for i, e in enumerate(v):
            if isinstance(e, bool) or not isinstance(e, (int, float)) or not math.isfinite(float(e)):
                raise self.error(f"{key}[{i}]", f"expected a finite number, got {e!r}")
            if (lo is not None and e < lo) or (hi is not None and e > hi):
                raise self.error(f"{key}[{i}]", f"{e!r} out of range ({_range_text(lo, hi, False)})")
            out.append(float(e))
        return tuple(out)

    def check_unknown(self) -> None:
        """Reject keys that nothing read (typos would otherwise be silently ignored)."""
        extra = sorted(set(self.data) - self._used)
        if extra:
            raise self.error(extra[0], f"unknown field (known here: {', '.join(sorted(self._used)) or 'none'})")


def _range_text(lo, hi, lo_open) -> str:
    if lo is not None and hi is not None:
        return f"allowed {'(' if lo_open else '['}{lo}, {hi}]"
    if lo is not None:
        return f"allowed {'>' if lo_open else '>='} {lo}"
    if hi is not None:
        return f"allowed <= {hi}"
    return "any"
