"""The method registry: the keys are the names used in sessions, results, file names and the GUI.
Plugins (workbench/engine/plugins.py) register their methods here."""

from __future__ import annotations

from workbench.engine.methods.amortized import AmortizedSupersampling
from workbench.engine.methods.base import Method
from workbench.engine.methods.jittered import JitteredReprojection
from workbench.engine.methods.noaa import NoAA
from workbench.engine.methods.taa import TemporalAA

METHODS: dict[str, type[Method]] = {
    "noaa": NoAA,
    "jittered": JitteredReprojection,
    "amortized": AmortizedSupersampling,
    "taa": TemporalAA,
}
DEFAULT_METHODS = ["noaa", "jittered", "ss2", "ss3", "ss4"]


def register(cls: type[Method]) -> type[Method]:
    METHODS[cls.key] = cls
    return cls
