"""speech step of the pipeline."""
