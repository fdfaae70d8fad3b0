"""Typed access to a parsed TOML/JSON table, with errors that name the file and the field."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.errors import WorkbenchError

_MISSING = object()


def read_table(path: Path) -> dict[str, Any]:
    """Parse a .toml or .json file into a dict (one-line error on failure)."""
    if not path.exists():
        raise WorkbenchError("file not found", file=path)
    if path.is_dir():
        raise WorkbenchError("is a folder, not a file", file=path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise WorkbenchError(f"cannot read: {exc}", file=path) from None
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise WorkbenchError(f"not valid {path.suffix.lstrip('.').upper() or 'TOML'}: {exc}", file=path) from None
    if not isinstance(data, dict):
        raise WorkbenchError("top level must be a table", file=path)
    return data


class Table:
    """A dict plus where it came from; each getter validates type and range."""

    def __init__(self, data: dict[str, Any], file: object, prefix: str = "") -> None:
        if not isinstance(data, dict):
            raise WorkbenchError("must be a table", file=file, field=prefix or None)
        self.data, self.file, self.prefix = data, file, prefix

    def path(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def has(self, key: str) -> bool:
        return key in self.data

    def _get(self, key: str, default: Any) -> Any:
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            raise WorkbenchError("is required", file=self.file, field=self.path(key))
        return default

    def _err(self, key: str, msg: str) -> WorkbenchError:
        return WorkbenchError(msg, file=self.file, field=self.path(key))

    def str(self, key: str, default: Any = _MISSING, choices: set[str] | None = None) -> str:
        v = self._get(key, default)
        if not isinstance(v, str):
            raise self._err(key, f"must be a string, got {type(v).__name__}")
        if choices is not None and v not in choices:
            raise self._err(key, f"unknown value '{v}' (one of {', '.join(sorted(choices))})")
        return v

    def bool(self, key: str, default: Any = _MISSING) -> bool:
        v = self._get(key, default)
        if not isinstance(v, bool):
            raise self._err(key, f"must be true or false, got {type(v).__name__}")
        return v

    def num(self, key: str, default: Any = _MISSING, lo: float | None = None, hi: float | None = None) -> float:
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self._err(key, f"must be a number, got {type(v).__name__}")
        try:
            v = float(v)
        except OverflowError:  # a JSON integer beyond float range
            raise self._err(key, "must be finite") from None
        if not math.isfinite(v):
            raise self._err(key, "must be finite")
        if lo is not None and v < lo:
            raise self._err(key, f"must be >= {lo}, got {v:g}")
        if hi is not None and v > hi:
            raise self._err(key, f"must be <= {hi}, got {v:g}")
        return v

    def int(self, key: str, default: Any = _MISSING, lo: int | None = None, hi: int | None = None) -> int:
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self._err(key, f"must be an integer, got {type(v).__name__}")
        if lo is not None and v < lo:
            raise self._err(key, f"must be >= {lo}, got {v}")
        if hi is not None and v > hi:
            raise self._err(key, f"must be <= {hi}, got {v}")
        return v

    def vec(self, key: str, n: int, default: Any = _MISSING, nonzero: bool = False) -> np.ndarray:
        v = self._get(key, default)
        ok = isinstance(v, (list, tuple)) and len(v) == n
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        if not ok:
            raise self._err(key, f"must be a list of {n} numbers")
        try:
            a = np.asarray(v, np.float64)
        except OverflowError:  # a JSON integer beyond float range
            raise self._err(key, "must be finite") from None
        if not np.all(np.isfinite(a)):
            raise self._err(key, "must be finite")
        if nonzero and not np.any(a):
            raise self._err(key, "must not be all zero")
        return a

    def table(self, key: str, default: Any = _MISSING) -> Table | None:
        v = self._get(key, default)
        if v is None:
            if default is _MISSING:  # a JSON null where a table is required
                raise self._err(key, "must be a table, got null")
            return None
        if not isinstance(v, dict):
            raise self._err(key, "must be a table")
        return Table(v, self.file, self.path(key))

    def list_of_tables(self, key: str, default: Any = _MISSING, min_len: int = 0) -> list[Table]:
        v = self._get(key, default)
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self._err(key, "must be a list of tables")
        if len(v) < min_len:
            raise self._err(key, f"needs at least {min_len} entries")
        return [Table(x, self.file, f"{self.path(key)}[{i}]") for i, x in enumerate(v)]

    def reject_unknown(self, known: set[str]) -> None:
        for k in self.data:
            if k not in known:
                raise self._err(k, f"unknown field (known: {', '.join(sorted(known))})")


# {{{ image sizes

MAX_SIZE = 8192
MAX_PIXELS = 16_777_216


def check_size(width: int, height: int, file: object = None, field: str = "size") -> None:
    if width < 1 or height < 1:
        raise WorkbenchError(f"resolution {width}x{height} must be at least 1x1", file=file, field=field)
    if width > MAX_SIZE or height > MAX_SIZE or width * height > MAX_PIXELS:
        raise WorkbenchError(
            f"resolution {width}x{height} is too large (at most {MAX_SIZE} per side, {MAX_PIXELS} pixels)",
            file=file, field=field,
        )


def parse_size(text: str, field: str = "--size") -> tuple[int, int]:
    """'WxH' (e.g. 512x384) as (w, h); anything else is a WorkbenchError naming `field`."""
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise WorkbenchError(f"'{text}' is not WxH (e.g. 512x384)", field=field) from None

# }}}
