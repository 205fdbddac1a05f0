"""Closed-loop evaluation: ``python evaluate.py robot=furuta controller=eic trajectory=composite_sine``."""

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from gpbal.config.schema import register_configs
from gpbal.pipeline.evaluate import run_evaluate

register_configs()


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        run_evaluate(cfg, HydraConfig.get().runtime.output_dir)
    except ValueError as err:  # bad configuration or input: one clear line, no traceback
        sys.exit(f"error: {err}")


if __name__ == "__main__":
    main()
