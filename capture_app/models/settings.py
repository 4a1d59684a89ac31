"""Settings being edited (a dataclass record), kept in the project as they change."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

from PySide6.QtCore import QObject, Signal


BASIC_SETTINGS: dict[str, tuple[str, ...]] = {
    "DetectionSettings": ("invert", "threshold_mode", "threshold", "min_area", "max_area",
                          "min_contrast", "background"),
    "TrackingSettings": ("gate", "max_coast", "max_fill_gap"),
}
"""The settings a form shows first, by settings class; the others sit under "Advanced"."""


class SettingsModel(QObject):
    """Holds one settings record (a frozen dataclass, e.g. ``DetectionSettings``).

    Every change is validated by the dataclass itself (its ``__post_init__``
    raises ValueError) and written to the project store at once through
    `save`.

    Parameters
    ----------
    settings_class : type
        The dataclass; its default instance is used until a store is attached.
    load : callable(store) -> settings
        Reads the saved record (defaults where nothing is saved).
    save : callable(store, settings)
        Writes the record (one transaction).
    """

    settingsChanged = Signal(object)

    def __init__(self, settings_class: type, load: Callable[[Any], Any] | None = None,
                 save: Callable[[Any, Any], None] | None = None, parent: QObject | None = None):
        super().__init__(parent)
        self.settings_class = settings_class
        self.settings = settings_class()
        self._load = load
        self._save = save
        self.store = None

    @property
    def fields(self) -> tuple[dataclasses.Field, ...]:
        return tuple(f for f in dataclasses.fields(self.settings_class) if f.init)

    def attach(self, store) -> None:
        """Use the settings saved in `store` and save there from now on.

        Raises
        ------
        ValueError
            When the saved settings are malformed (the defaults are used then).
        """
        self.store = store
        try:
            settings = self._load(store) if (store is not None and self._load) else \
                self.settings_class()
        except ValueError:
            self._set(self.settings_class(), save=False)
            raise
        self._set(settings, save=False)

    def set_value(self, name: str, value: Any) -> None:
        """Change one field; raises ValueError (nothing changes) if the dataclass refuses it."""
        if getattr(self.settings, name) == value:
            return
        self._set(dataclasses.replace(self.settings, **{name: value}))

    def set_settings(self, settings: Any) -> None:
        """Replace the whole record at once (saved); nothing changes if it is equal.

        Raises
        ------
        TypeError
            When `settings` is not a record of the model's class.
        """
        if not isinstance(settings, self.settings_class):
            raise TypeError(f"expected {self.settings_class.__name__}, got "
                            f"{type(settings).__name__}")
        self._set(settings)

    def reset(self) -> None:
        """Back to the dataclass defaults (saved)."""
        self._set(self.settings_class())

    def _set(self, settings: Any, save: bool = True) -> None:
        if settings == self.settings and save:
            return
        self.settings = settings
        if save and self.store is not None and self._save is not None:
            self._save(self.store, settings)
        self.settingsChanged.emit(settings)
