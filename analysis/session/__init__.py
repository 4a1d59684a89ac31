"""session step of the pipeline."""
