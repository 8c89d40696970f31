"""Training loops for the project's networks (perception: segmenter, classifier)."""
