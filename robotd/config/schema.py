"""A small typed reader for nested YAML mappings that names the path of every bad field.

Why not pydantic: its messages are its own (``Input should be a valid number``),
and we want exactly one line of the form ``controller.k1: expected a number > 0,
got -1`` with no new dependency.
"""

from __future__ import annotations

import math
from typing import Any

_REQUIRED: Any = object()


__all__ = ["ConfigError", "Node", "check_number"]


class ConfigError(Exception):
    """A user mistake in a config: ``path: message``. Shown without a traceback, exit 2."""

    def __init__(self, path: str, message: str):
        super().__init__(f"{path}: {message}" if path else message)
        self.path = path
        self.message = message


def _show(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 40 else s[:37] + "..."


class Node:
    """One mapping in the config; remembers which keys were read so leftovers are typos."""

    def __init__(self, data: Any, path: str):
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(path or "(top level)", f"expected a mapping, got {_show(data)}")
        self.data = data
        self.path = path
        self._seen: set[str] = set()

    def _p(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        self._seen.add(key)
        if key not in self.data:
            if default is _REQUIRED:
                raise ConfigError(self._p(key), "missing (required)")
            return default
        return self.data[key]

    def section(self, key: str, required: bool = False) -> Node:
        v = self.raw(key, _REQUIRED if required else None)
        return Node(v, self._p(key))

    def number(
        self,
        key: str,
        default: Any = _REQUIRED,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
    ) -> float:
        v = self.raw(key, default)
        return check_number(v, self._p(key), gt=gt, ge=ge, lt=lt, le=le)

    def integer(self, key: str, default: Any = _REQUIRED, *, ge: int | None = None, le: int | None = None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(self._p(key), f"expected an integer, got {_show(v)}")
        if ge is not None and v < ge:
            raise ConfigError(self._p(key), f"expected an integer ≥ {ge}, got {v}")
        if le is not None and v > le:
            raise ConfigError(self._p(key), f"expected an integer ≤ {le}, got {v}")
        return v

    def boolean(self, key: str, default: Any = _REQUIRED) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise ConfigError(self._p(key), f"expected true or false, got {_show(v)}")
        return v

    def string(self, key: str, default: Any = _REQUIRED, choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str) or not v:
            raise ConfigError(self._p(key), f"expected a non-empty string, got {_show(v)}")
        if choices is not None and v not in choices:
            raise ConfigError(self._p(key), f"expected one of {', '.join(choices)}; got {_show(v)}")
        return v

    def point(self, key: str, default: Any = _REQUIRED) -> tuple[float, float]:
        v = self.raw(key, default)
        p = self._p(key)
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ConfigError(p, f"expected a point [x, y], got {_show(v)}")
        return (check_number(v[0], f"{p}[0]"), check_number(v[1], f"{p}[1]"))

    def items(self, key: str) -> list[Node]:
        v = self.raw(key, [])
        if not isinstance(v, list):
            raise ConfigError(self._p(key), f"expected a list, got {_show(v)}")
        return [Node(item, f"{self._p(key)}[{i}]") for i, item in enumerate(v)]

    def done(self) -> None:
        extra = sorted(set(self.data) - self._seen, key=str)
        if extra:
            known = ", ".join(sorted(self._seen)) or "none"
            raise ConfigError(self._p(str(extra[0])), f"unknown field (known fields here: {known})")


def check_number(
    v: Any,
    path: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(path, f"expected a finite number, got {_show(v)}")
    v = float(v)
    for bound, ok, sym in ((gt, lambda b: v > b, ">"), (ge, lambda b: v >= b, "≥"),
                           (lt, lambda b: v < b, "<"), (le, lambda b: v <= b, "≤")):
        if bound is not None and not ok(bound):
            raise ConfigError(path, f"expected a number {sym} {bound:g}, got {v:g}")
    return v
