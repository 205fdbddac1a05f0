"""Collect data, fit the GPs, write a checkpoint: ``python train.py robot=furuta data.n_train=800``
(installed: ``gpbal-train``)."""

from gpbal.cli import train

if __name__ == "__main__":
    train()
