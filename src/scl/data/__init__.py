"""Datasets on disk: generated scenes, ground truth and observations, written in parallel,
resumable, validated on read."""
