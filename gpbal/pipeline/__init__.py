"""Pipelines: the only place where Hydra configs are turned into typed library objects."""
