"""A form of every synthesis lever, generated from :func:`vsynth.synthesis.config.levers` (one control per
:class:`~vsynth.synthesis.config.SynthesisConfig` field the dialog shows), so a new lever needs no
dialog code."""

from __future__ import annotations

from dataclasses import replace

from PySide6.QtWidgets import QCheckBox, QComboBox, QDoubleSpinBox, QFormLayout, QHBoxLayout, QSpinBox, QWidget

from vsynth.synthesis.config import SynthesisConfig, levers

__all__ = ["ConfigForm"]

_LABELS = {"n_units": "units per phone (K)"}


class ConfigForm(QWidget):
    """Controls for the dialog levers of ``config``; :meth:`config` reads them back."""

    def __init__(self, config: SynthesisConfig | None = None, parent=None):
        super().__init__(parent)
        self._base = config or SynthesisConfig()
        # two columns of label / control rows, in declaration order, so the dialog fits a 1280 x 800 screen
        row = QHBoxLayout(self)
        row.setContentsMargins(0, 0, 0, 0)
        shown = [lv for lv in levers() if lv.dialog]
        half = (len(shown) + 1) // 2
        self.controls: dict[str, QWidget] = {}
        for column in (shown[:half], shown[half:]):
            form = QFormLayout()
            row.addLayout(form, 1)
            for lv in column:
                w = self._control(lv)
                w.setToolTip(lv.help)
                w.setObjectName(f"lever_{lv.name}")
                self.controls[lv.name] = w
                form.addRow(_LABELS.get(lv.name, lv.name.replace("_", " ")), w)
        self.set_config(self._base)

    @staticmethod
    def _control(lv) -> QWidget:
        if lv.type is bool:
            return QCheckBox()
        if lv.choices is not None:
            c = QComboBox()
            c.addItems([str(x) for x in lv.choices])
            return c
        if lv.type is int:
            s = QSpinBox()
            s.setRange(int(lv.range[0]), int(lv.range[1]))
            if lv.odd:
                s.setSingleStep(2)
            return s
        d = QDoubleSpinBox()
        d.setDecimals(3)
        d.setRange(float(lv.range[0]), float(lv.range[1]))
        d.setSingleStep(0.1)
        return d

    def set_config(self, config: SynthesisConfig) -> None:
        """Show ``config``'s values."""
        self._base = config
        for lv in levers():
            w = self.controls.get(lv.name)
            value = getattr(config, lv.name)
            if isinstance(w, QCheckBox):
                w.setChecked(bool(value))
            elif isinstance(w, QComboBox):
                w.setCurrentIndex([str(x) for x in lv.choices].index(str(value)))
            elif w is not None:
                w.setValue(value)

    def config(self) -> SynthesisConfig:
        """The config the controls show (fields the dialog does not show keep their values)."""
        values = {}
        for lv in levers():
            w = self.controls.get(lv.name)
            if isinstance(w, QCheckBox):
                values[lv.name] = w.isChecked()
            elif isinstance(w, QComboBox):
                values[lv.name] = lv.choices[w.currentIndex()]
            elif w is not None:
                values[lv.name] = lv.type(w.value())
        return replace(self._base, **values)
