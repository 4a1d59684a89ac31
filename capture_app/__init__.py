"""PySide6 + pyqtgraph workbench GUI: views and controllers over ``analysis``."""
