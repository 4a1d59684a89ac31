"""A form with one control per field of a settings dataclass, generated from its fields.

The control follows the field's type (int -> spin box, float -> double spin
box, bool -> check box, str with choices or Literal -> combo box, other ->
text). The row's label (with the unit), the spin box's range, step and
decimals, and the help come from the field's declaration
(:func:`analysis.settings.setting`: ``label``, ``unit``, ``low``, ``above``,
``high``, ``step``, ``decimals``, ``help``) where the dataclass gives them;
help from the class docstring's Attributes section otherwise.
"""

from __future__ import annotations

import dataclasses
import math
import re
import typing
from typing import Any

from PySide6.QtCore import Qt

from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFormLayout, QLabel,
                               QLineEdit, QSpinBox, QToolButton, QVBoxLayout, QWidget)

from capture_app.models.messages import MessageLog


def attribute_help(cls: type) -> dict[str, tuple[str, str]]:
    """``{field: (type text, description)}`` from a numpydoc Attributes/Parameters section.

    A line ``a, b : float`` documents both fields; a type written as
    ``{"x", "y"}`` lists the choices of a string field.
    """
    lines = (cls.__doc__ or "").splitlines()
    out: dict[str, tuple[str, str]] = {}
    head = re.compile(r"^(\s*)(\w+(?:\s*,\s*\w+)*)\s*:\s*(.*)$")
    i = 0
    while i < len(lines):
        m = head.match(lines[i])
        if not m:
            i += 1
            continue
        indent = len(m.group(1))
        body = []
        i += 1
        while i < len(lines) and lines[i].strip() and \
                len(lines[i]) - len(lines[i].lstrip()) > indent:
            body.append(lines[i].strip())
            i += 1
        for name in re.split(r"\s*,\s*", m.group(2)):
            out[name] = (m.group(3).strip(), " ".join(body))
    return out


def _label(f: dataclasses.Field) -> str:
    """The row label of a field: its declared label (or name) and unit, ``"min area (px)"``."""
    label = f.metadata.get("label") or f.name.replace("_", " ")
    return f"{label} ({f.metadata['unit']})" if f.metadata.get("unit") else label


def _doc_choices(type_text: str) -> tuple[str, ...]:
    m = re.fullmatch(r"\{(.*)\}", type_text.strip())
    if not m:
        return ()
    return tuple(re.findall(r"[\"']([^\"']*)[\"']", m.group(1)))


class SettingsForm(QWidget):
    """Controls over a :class:`~capture_app.models.settings.SettingsModel`."""

    def __init__(self, model, messages: MessageLog, parent: QWidget | None = None):
        super().__init__(parent)
        self.model = model
        self.messages = messages
        self.controls: dict[str, QWidget] = {}
        from capture_app.models.settings import BASIC_SETTINGS

        basic = set(BASIC_SETTINGS.get(model.settings_class.__name__, ()))
        outer = QVBoxLayout(self)
        outer.setContentsMargins(2, 2, 2, 2)
        layout = QFormLayout()
        outer.addLayout(layout)
        # a label too long for the width goes above its control: the form fits a narrow panel
        layout.setRowWrapPolicy(QFormLayout.RowWrapPolicy.WrapLongRows)
        self.advanced_toggle = QToolButton(self)
        self.advanced_toggle.setCheckable(True)
        self.advanced_toggle.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextBesideIcon)
        self.advanced_toggle.setArrowType(Qt.ArrowType.RightArrow)
        self.advanced = QWidget(self)
        advanced = QFormLayout(self.advanced)
        advanced.setContentsMargins(12, 0, 0, 0)
        advanced.setRowWrapPolicy(QFormLayout.RowWrapPolicy.WrapLongRows)
        self.advanced_toggle.toggled.connect(self._show_advanced)
        outer.addWidget(self.advanced_toggle)
        outer.addWidget(self.advanced)
        outer.addStretch(1)
        hints = typing.get_type_hints(model.settings_class)
        helps = attribute_help(model.settings_class)
        for f in model.fields:
            hint = hints.get(f.name, type(getattr(model.settings, f.name)))
            if hint is dict or typing.get_origin(hint) is dict or dataclasses.is_dataclass(hint):
                continue  # nested records and regions of interest are edited elsewhere
            type_text, doc = helps.get(f.name, ("", ""))
            control = self._control(f, hint, _doc_choices(type_text))
            tip = f.metadata.get("help") or doc
            # the explanation first; the name the files and the command line use last
            control.setToolTip(f"{tip}\n(setting '{f.name}')" if tip else f"setting '{f.name}'")
            self.controls[f.name] = control
            row_label = QLabel(_label(f), self)
            row_label.setToolTip(control.toolTip())
            (layout if not basic or f.name in basic else advanced).addRow(row_label, control)
        n_advanced = advanced.rowCount()
        self.advanced_toggle.setText(f"Advanced settings ({n_advanced})")
        self.advanced_toggle.setVisible(bool(basic) and n_advanced > 0)
        self._show_advanced(not basic)
        model.settingsChanged.connect(self.update_from_model)
        self.update_from_model(model.settings)

    def _show_advanced(self, on: bool) -> None:
        self.advanced.setVisible(on)
        self.advanced_toggle.setArrowType(Qt.ArrowType.DownArrow if on else Qt.ArrowType.RightArrow)

    def _control(self, f: dataclasses.Field, hint: Any, doc_choices=()) -> QWidget:
        meta = f.metadata
        origin = typing.get_origin(hint)
        choices = meta.get("choices") or doc_choices
        if origin is typing.Literal:
            choices = typing.get_args(hint)
        if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
            args = [a for a in typing.get_args(hint) if a is not type(None)]
            hint = args[0] if len(args) == 1 else hint
        if choices:
            w = QComboBox(self)
            for c in choices:
                w.addItem(str(c), c)
            w.currentIndexChanged.connect(lambda _i, n=f.name, w=w: self._write(n, w.currentData()))
        elif hint is bool:
            w = QCheckBox(self)
            w.toggled.connect(lambda v, n=f.name: self._write(n, bool(v)))
        elif hint is int:
            w = QSpinBox(self)
            low = meta["above"] + 1 if "above" in meta else meta.get("low", 0)
            w.setRange(int(math.ceil(low)), int(meta.get("high", 1_000_000)))
            w.setSingleStep(int(meta.get("step", 1)))
            w.setKeyboardTracking(False)
            w.valueChanged.connect(lambda v, n=f.name: self._write(n, int(v)))
        elif hint is float:
            w = QDoubleSpinBox(self)
            decimals = int(meta.get("decimals", 3))
            w.setDecimals(decimals)
            low = meta["above"] + 10.0 ** -decimals if "above" in meta else meta.get("low", -1e4)
            w.setRange(float(low), float(meta.get("high", 1e6)))
            w.setSingleStep(float(meta.get("step", 0.1)))
            w.setKeyboardTracking(False)
            w.valueChanged.connect(lambda v, n=f.name: self._write(n, float(v)))
        else:
            w = QLineEdit(self)
            w.editingFinished.connect(lambda n=f.name, w=w: self._write_text(n, w.text()))
        return w

    def _write_text(self, name: str, text: str) -> None:
        current = getattr(self.model.settings, name)
        try:
            if isinstance(current, tuple):
                value: Any = tuple(type(current[0])(x) if current else float(x)
                                   for x in re.split(r"[,\s]+", text.strip()) if x)
            elif current is None or isinstance(current, str):
                value = text if text.strip() or current is not None else None
            else:
                value = type(current)(text)
        except (TypeError, ValueError):
            self.messages.error(f"setting '{name}': cannot read {text!r}")
            self.update_from_model(self.model.settings)
            return
        self._write(name, value)

    def _write(self, name: str, value: Any) -> None:
        try:
            self.model.set_value(name, value)
        except (TypeError, ValueError) as exc:
            self.messages.exception(exc, f"setting '{name}' refused")
            self.update_from_model(self.model.settings)

    def update_from_model(self, settings: Any) -> None:
        """Show the values of `settings` in the controls (without writing back)."""
        for name, w in self.controls.items():
            value = getattr(settings, name)
            w.blockSignals(True)
            if isinstance(w, QComboBox):
                i = w.findData(value)
                w.setCurrentIndex(max(i, 0))
            elif isinstance(w, QCheckBox):
                w.setChecked(bool(value))
            elif isinstance(w, (QSpinBox, QDoubleSpinBox)):
                w.setValue(value)
            else:
                w.setText(", ".join(str(x) for x in value) if isinstance(value, tuple)
                          else ("" if value is None else str(value)))
            w.blockSignals(False)
