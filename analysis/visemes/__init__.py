"""visemes step of the pipeline."""
