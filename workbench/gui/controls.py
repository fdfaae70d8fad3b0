"""Qt controls of the workbench: the transport bar and one parameter panel per method.

Controls only call the model's setters (through callbacks the window gives them) and show its
state; they hold no state of their own beyond the widgets. Parameter widgets are made from each
method's `PARAMS` (number -> spin box with its range, choices -> combo box), so a new method's
knobs (e.g. taa's) appear without code here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from PySide6 import QtCore, QtWidgets

from workbench.engine.methods import method_class
from workbench.engine.methods.base import Param


def _no_focus(w: QtWidgets.QWidget) -> QtWidgets.QWidget:
    w.setFocusPolicy(QtCore.Qt.NoFocus)  # keys (Space, arrows) stay with the window's shortcuts
    return w


class Transport(QtWidgets.QWidget):
    """Reset, step back, play/pause, step forward, the frame slider and the frame readout."""

    def __init__(self, first: int, last: int, on_frame: Callable[[int], None], on_play: Callable[[bool], None],
                 on_reset: Callable[[], None]) -> None:
        super().__init__()
        lay = QtWidgets.QHBoxLayout(self)
        lay.setContentsMargins(4, 2, 4, 2)
        self.first, self.last = first, last
        self.reset_button = _no_focus(QtWidgets.QPushButton("Reset"))
        self.back_button = _no_focus(QtWidgets.QPushButton("◀ Step"))
        self.play_button = _no_focus(QtWidgets.QPushButton("Play"))
        self.play_button.setCheckable(True)
        self.forward_button = _no_focus(QtWidgets.QPushButton("Step ▶"))
        self.slider = _no_focus(QtWidgets.QSlider(QtCore.Qt.Horizontal))
        self.slider.setRange(first, last)
        self.slider.setPageStep(1)
        self.label = QtWidgets.QLabel()
        self.label.setMinimumWidth(170)
        for w in (self.reset_button, self.back_button, self.play_button, self.forward_button):
            lay.addWidget(w)
        lay.addWidget(self.slider, 1)
        lay.addWidget(self.label)
        self.reset_button.clicked.connect(on_reset)
        self.back_button.clicked.connect(lambda: on_frame(self.slider.value() - 1))
        self.forward_button.clicked.connect(lambda: on_frame(self.slider.value() + 1))
        self.play_button.toggled.connect(on_play)
        self.slider.valueChanged.connect(on_frame)

    def show_frame(self, t: int, status: str) -> None:
        with QtCore.QSignalBlocker(self.slider):
            self.slider.setValue(t)
        self.label.setText(f"frame {t} / {self.last}  {status}")

    def show_playing(self, playing: bool) -> None:
        with QtCore.QSignalBlocker(self.play_button):
            self.play_button.setChecked(playing)
        self.play_button.setText("Pause" if playing else "Play")


def param_widget(spec: Param, value: Any, on_change: Callable[[Any], None]) -> QtWidgets.QWidget:
    if spec.choices is not None:
        w = QtWidgets.QComboBox()
        w.addItems(list(spec.choices))
        w.setCurrentText(str(value))
        w.currentTextChanged.connect(on_change)
    elif isinstance(spec.default, int) and not isinstance(spec.default, bool):
        w = QtWidgets.QSpinBox()
        w.setRange(int(spec.lo if spec.lo is not None else -10**6), int(spec.hi if spec.hi is not None else 10**6))
        w.setValue(int(value))
        w.setKeyboardTracking(False)  # one change per edit, not per typed digit (each restarts a method)
        w.valueChanged.connect(on_change)
    else:
        w = QtWidgets.QDoubleSpinBox()
        w.setDecimals(4)
        w.setRange(float(spec.lo if spec.lo is not None else -1e6), float(spec.hi if spec.hi is not None else 1e6))
        w.setSingleStep(max((w.maximum() - w.minimum()) / 200, 1e-3))
        w.setValue(float(value))
        w.setKeyboardTracking(False)
        w.valueChanged.connect(on_change)
    w.setToolTip(spec.doc)
    return w


class ParamPanel(QtWidgets.QWidget):
    """One group box per method with a widget per parameter; the stratified view's n; display toggles;
    and one per user shader with its declared parameters."""

    def __init__(self, keys: list[str], params: Callable[[str], dict[str, Any]],
                 on_param: Callable[[str, str, Any], None], stratified: tuple[int | None, list[int]],
                 on_stratified: Callable[[int], None], editable: bool = True,
                 materials: list[tuple[str, list[tuple[str, float, float, float, str]]]] | None = None) -> None:
        super().__init__()
        lay = QtWidgets.QVBoxLayout(self)
        self.widgets: dict[tuple[str, str], QtWidgets.QWidget] = {}
        # User shaders' parameters as the scene sets them, with their declared ranges (read-only:
        # they belong to the scene file, which the run was made from).
        self.material_labels: dict[tuple[str, str], QtWidgets.QLabel] = {}
        for title, rows in materials or []:
            box = QtWidgets.QGroupBox(title)
            form = QtWidgets.QFormLayout(box)
            for name, value, lo, hi, doc in rows:
                label = QtWidgets.QLabel(f"{value:g}  [{lo:g}, {hi:g}]")
                label.setToolTip(doc)
                form.addRow(name, label)
                self.material_labels[(title, name)] = label
            lay.addWidget(box)
        n, choices = stratified
        self.stratified_box: QtWidgets.QComboBox | None = None
        if n is not None:
            box = QtWidgets.QGroupBox("stratified")
            form = QtWidgets.QFormLayout(box)
            self.stratified_box = QtWidgets.QComboBox()
            self.stratified_box.addItems([str(c) for c in choices])
            self.stratified_box.setCurrentText(str(n))
            self.stratified_box.currentTextChanged.connect(lambda v: on_stratified(int(v)))
            self.stratified_box.setToolTip("n: n×n jittered samples per pixel, box-filtered (ssN)")
            form.addRow("n", self.stratified_box)
            lay.addWidget(box)
        for key in keys:
            cls, fixed = method_class(key)
            specs = {k: v for k, v in cls.PARAMS.items() if k not in fixed}
            if not specs:
                continue
            box = QtWidgets.QGroupBox(key)
            form = QtWidgets.QFormLayout(box)
            values = params(key)
            for name, spec in specs.items():
                w = param_widget(spec, values[name], lambda v, k=key, p=name: on_param(k, p, v))
                w.setEnabled(editable)
                form.addRow(name, w)
                self.widgets[(key, name)] = w
            lay.addWidget(box)
        lay.addStretch(1)
