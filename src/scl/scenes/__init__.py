"""scenes stage of the scl pipeline."""
