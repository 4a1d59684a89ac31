"""Messages for the person at the window: errors, warnings, results of jobs."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

from PySide6.QtCore import QObject, Signal

LEVELS = ("info", "warning", "error")
_PYSIDE_WRAPPER = re.compile(r"^Error calling Python override of [\w:]+\(\): ")


@dataclass(frozen=True)
class Message:
    """One message shown in the window."""

    time: float
    level: str
    text: str
    details: str = ""


class MessageLog(QObject):
    """Every message shown to the user, in order; widgets subscribe to `added`."""

    added = Signal(object)

    def __init__(self, parent: QObject | None = None):
        super().__init__(parent)
        self.messages: list[Message] = []

    def add(self, level: str, text: str, details: str = "") -> Message:
        """Append a message of `level` (info, warning, error) and tell the views."""
        if level not in LEVELS:
            raise ValueError(f"level must be one of {LEVELS}, got {level!r}")
        msg = Message(time.time(), level, str(text), details)
        self.messages.append(msg)
        self.added.emit(msg)
        return msg

    def info(self, text: str) -> Message:
        return self.add("info", text)

    def warning(self, text: str) -> Message:
        return self.add("warning", text)

    def error(self, text: str, details: str = "") -> Message:
        return self.add("error", text, details)

    def exception(self, exc: BaseException, context: str = "") -> Message:
        """Show an exception as one readable line (the traceback goes into the details)."""
        details = getattr(exc, "gui_traceback", "")
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        text = _PYSIDE_WRAPPER.sub("", text)  # raised inside a Qt virtual (undo, redo, paint)
        if not isinstance(exc, ValueError):
            text = f"{type(exc).__name__}: {text}"
        if context:
            text = f"{context}: {text}"
        return self.error(text, details)
