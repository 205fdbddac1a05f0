"""Collect data, fit the GPs, write a checkpoint: ``python train.py robot=furuta data.n_train=800``."""

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from gpbal.config.schema import register_configs, validate
from gpbal.config.seeds import resolve_seeds

register_configs()


@hydra.main(config_path="conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        # the config first: torch, GPyTorch, Lightning and wandb take seconds to import
        resolve_seeds(cfg)
        validate(cfg)
        from gpbal.pipeline.train import run_train

        run_train(cfg, HydraConfig.get().runtime.output_dir)
    except ValueError as err:  # bad configuration or input: one clear line, no traceback
        sys.exit(f"error: {err}")


if __name__ == "__main__":
    main()
