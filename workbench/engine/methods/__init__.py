"""The methods: the registry (registry.py), a key's class, and making a method on a renderer."""

from __future__ import annotations

import re
from typing import Any

from workbench.core.errors import WorkbenchError
from workbench.engine.methods.base import FrameOutput, Method, Param
from workbench.engine.methods.registry import DEFAULT_METHODS, METHODS, register
from workbench.engine.methods.stratified import Stratified
from workbench.engine.render import Renderer


def method_class(key: str, file: object = None, field: str = "methods") -> tuple[type[Method], dict[str, Any]]:
    """The class and fixed parameters behind a method key (`ssN` is Stratified with n = N)."""
    m = re.fullmatch(r"ss(\d+)", key)
    if m and 1 <= int(m.group(1)) <= 16:
        return Stratified, {"n": int(m.group(1))}
    if key in METHODS:
        return METHODS[key], {}
    from workbench.engine import plugins  # an installed package's method (entry point), loaded on first need

    if plugins.load_entry_points() and key in METHODS:
        return METHODS[key], {}
    known = ", ".join(sorted(METHODS) + ["ss2", "ss3", "ss4"])
    raise WorkbenchError(f"unknown method '{key}' (known: {known}){plugins.missing_hint()}", file=file, field=field)


def make_method(key: str, renderer: Renderer, params: dict[str, Any] | None = None, seed: int = 0) -> Method:
    cls, fixed = method_class(key)
    p = dict(params or {})
    p.update(fixed)
    return cls(renderer, seed=seed, **p)


__all__ = ["METHODS", "DEFAULT_METHODS", "FrameOutput", "Method", "Param", "make_method", "method_class", "register"]
