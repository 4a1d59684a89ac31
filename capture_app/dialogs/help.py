"""The keyboard and mouse help (F1): formatted text in a window of its own."""

from __future__ import annotations

from PySide6.QtWidgets import QDialog, QDialogButtonBox, QTextBrowser, QVBoxLayout, QWidget

KEYS = (
    ("Playback", (("Space", "play / pause"),
                  ("Left / Right", "previous / next frame"),
                  ("Shift+Left / Shift+Right", "10 frames back / forward"),
                  ("Home / End", "first / last frame"))),
    ("Views", (("F", "fit the images"),
               ("mouse wheel", "zoom"),
               ("drag", "pan"),
               ("drag a marker or label", "move it (saved at once)"),
               ("click", "place the marker chosen in a panel, when labelling or correcting "
                         "is on"))),
    ("Labelling and correcting", (("S", "skip the marker offered (one this camera does not "
                                        "see): it is not offered in that view again"),
                                  ("Esc", "stop placing markers"),
                                  ("Ctrl+Left / Ctrl+Right", "previous / next flagged frame "
                                                             "of the chosen marker"))),
    ("Edits", (("Ctrl+Z", "undo"), ("Ctrl+Shift+Z", "redo"))),
    ("Timeline", (("start boxes", "each camera's offset: click into a box before the "
                                  "mouse wheel changes it"),)),
)
"""Sections of (key, what it does)."""


def help_html() -> str:
    """The help as HTML: one table per section."""
    parts = ["<h3>Keyboard and mouse</h3>"]
    for title, rows in KEYS:
        parts.append(f"<p><b>{title}</b></p><table cellspacing='2' cellpadding='3'>")
        parts += [f"<tr><td style='white-space:nowrap'><code>{key}</code></td><td>{what}</td></tr>"
                  for key, what in rows]
        parts.append("</table>")
    return "".join(parts)


class HelpDialog(QDialog):
    """A window with the keyboard and mouse help; it may stay open beside the work."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.setWindowTitle("Keyboard and mouse")
        self.text = QTextBrowser(self)
        self.text.setHtml(help_html())
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Close, parent=self)
        buttons.rejected.connect(self.close)
        lay = QVBoxLayout(self)
        lay.addWidget(self.text, 1)
        lay.addWidget(buttons)
        self.resize(520, 520)
