"""The messages panel: every error, warning and result, newest last."""

from __future__ import annotations

import time

from PySide6.QtGui import QBrush, QColor
from PySide6.QtWidgets import QListWidget, QListWidgetItem, QVBoxLayout, QWidget

from capture_app.models.messages import Message, MessageLog

_COLORS = {"info": None, "warning": "#b36b00", "error": "#c01818"}


class MessagesPanel(QWidget):
    """A list over a :class:`MessageLog`."""

    def __init__(self, log: MessageLog, parent: QWidget | None = None):
        super().__init__(parent)
        self.log = log
        self.list = QListWidget(self)
        self.list.setWordWrap(True)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.list)
        for msg in log.messages:
            self._add(msg)
        log.added.connect(self._add)

    def _add(self, msg: Message) -> None:
        stamp = time.strftime("%H:%M:%S", time.localtime(msg.time))
        item = QListWidgetItem(f"{stamp}  {msg.level:<7}  {msg.text}")
        if msg.details:
            item.setToolTip(msg.details)
        if _COLORS[msg.level]:
            item.setForeground(QBrush(QColor(_COLORS[msg.level])))
        self.list.addItem(item)
        self.list.scrollToBottom()
