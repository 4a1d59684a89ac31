"""animation step of the pipeline."""
