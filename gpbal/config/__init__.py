"""Structured-config schemas behind conf/ and their validation (schema.py)."""
