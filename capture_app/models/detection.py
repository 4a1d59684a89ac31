"""The detection settings being edited, kept in the project as they change."""

from __future__ import annotations

import dataclasses
from typing import Any

from PySide6.QtCore import QObject, Signal

SETTINGS_KIND = "settings"
SETTINGS_NAME = "detection"


class DetectionModel(QObject):
    """Holds one ``DetectionSettings`` (a frozen or plain dataclass).

    Every change is validated by the dataclass itself (its ``__post_init__``)
    and written to the project store at once, as the document
    ``("settings", "detection")``.
    """

    settingsChanged = Signal(object)

    def __init__(self, settings_class: type, parent: QObject | None = None):
        super().__init__(parent)
        self.settings_class = settings_class
        self.settings = settings_class()
        self.store = None

    @property
    def fields(self) -> tuple[dataclasses.Field, ...]:
        return tuple(f for f in dataclasses.fields(self.settings_class) if f.init)

    def attach(self, store) -> None:
        """Load the settings saved in `store` (defaults where absent) and save there from now on."""
        self.store = store
        saved = store.get_document(SETTINGS_KIND, SETTINGS_NAME) if store is not None else None
        settings = self.settings_class()
        if isinstance(saved, dict):
            known = {f.name for f in self.fields}
            saved = {k: v for k, v in saved.items() if k in known}
            try:
                if hasattr(self.settings_class, "from_json"):
                    settings = self.settings_class.from_json(saved)
                else:
                    settings = self.settings_class(**{k: _from_json(getattr(settings, k), v)
                                                      for k, v in saved.items()})
            except (TypeError, ValueError):
                settings = self.settings_class()
        self._set(settings, save=False)

    def set_value(self, name: str, value: Any) -> None:
        """Change one field; raises ValueError (nothing changes) if the dataclass refuses it."""
        if getattr(self.settings, name) == value:
            return
        self._set(dataclasses.replace(self.settings, **{name: value}))

    def reset(self) -> None:
        self._set(self.settings_class())

    def _set(self, settings: Any, save: bool = True) -> None:
        if settings == self.settings and save:
            return
        self.settings = settings
        if save and self.store is not None:
            data = settings.to_json() if hasattr(settings, "to_json") else dataclasses.asdict(settings)
            self.store.put_document(SETTINGS_KIND, SETTINGS_NAME, data)
        self.settingsChanged.emit(settings)


def _from_json(default: Any, value: Any) -> Any:
    if isinstance(default, tuple) and isinstance(value, list):
        return tuple(value)
    return value
