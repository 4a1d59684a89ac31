"""Plain models with Qt signals: state lives here, widgets only show and edit it."""
