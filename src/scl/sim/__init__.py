"""sim stage of the scl pipeline."""
