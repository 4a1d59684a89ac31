"""capture step of the pipeline."""
