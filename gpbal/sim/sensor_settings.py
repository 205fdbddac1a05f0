"""Settings of the ``encoder`` sensor pipeline (``sim.encoder``), a plain dataclass without torch so that the
config schema can validate them before the heavy imports (:mod:`gpbal.sim.sensors` builds the sensor)."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["EncoderSettings", "check_noise_std"]


@dataclass
class EncoderSettings:
    """The ``encoder`` sensor pipeline (``sim.encoder``).

    Attributes:
        quantize: round the positions to the robot's encoder resolution.
        noise_std: ``m + n`` standard deviations of white position noise (rad or m) added before quantisation;
            None: no noise.
        noise_seed: seed of the noise generator, restarted at every batch; None: the run's evaluation seed.
        rate: velocity (and position sampling) rate in Hz; None: once per control step. Its period must be a
            whole multiple of the plant step.
        cutoff: first-order velocity filter cut-off (rad/s).
    """

    quantize: bool = True
    noise_std: list[float] | None = None
    noise_seed: int | None = None
    rate: float | None = None
    cutoff: float = 150.0

    def __post_init__(self) -> None:
        if self.rate is not None and not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"sim.encoder.rate must be a finite number > 0 (Hz) or null, got {self.rate}")
        if not (math.isfinite(self.cutoff) and self.cutoff > 0):
            raise ValueError(f"sim.encoder.cutoff must be a finite number > 0 (rad/s), got {self.cutoff}")


def check_noise_std(noise_std: list[float], m: int, n: int) -> None:
    """``ValueError`` unless ``noise_std`` has one entry ``>= 0`` per measured position (``m + n``)."""
    if len(noise_std) != m + n or any(v < 0 for v in noise_std):
        raise ValueError(f"sensor noise_std needs {m + n} entries >= 0, got {list(noise_std)}")
