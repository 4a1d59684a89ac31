"""Widgets: views over the models in :mod:`capture_app.models`."""
