"""Typed values shared by every stage, and the JSON formats of the public contract."""
