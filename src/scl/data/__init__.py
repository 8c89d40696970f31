"""data stage of the scl pipeline."""
