"""A config of ``conf/`` composed outside a Hydra entry point (the analysis CLIs), with the schemas registered."""

from __future__ import annotations

import os

from omegaconf import DictConfig

__all__ = ["CONF_DIR", "compose_config"]

#: the repository's ``conf/`` (beside the ``gpbal`` package)
CONF_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "conf")


def compose_config(name: str, overrides: list[str]) -> DictConfig:
    """``conf/<name>.yaml`` with ``overrides`` (Hydra override strings), validated against the schemas."""
    from hydra import compose, initialize_config_dir

    from gpbal.config.schema import register_configs

    register_configs()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return compose(name, overrides=list(overrides))
