"""The data collectors' settings and their checks, without torch: :mod:`gpbal.data.collect`'s collectors derive
from them (``class OpenLoopCollector(OpenLoopSettings)``), so the config checks (:mod:`gpbal.pipeline.precheck`)
validate ``data.collector`` before the heavy imports."""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpbal.sim.sensor_settings import check_noise_std

__all__ = ["MIN_TRAIN_POINTS", "OpenLoopSettings", "TrackingTrialsSettings"]

#: the fewest training points a GP fit is given (data.n_train, and each part of a closed-loop-data split)
MIN_TRAIN_POINTS = 10


@dataclass
class OpenLoopSettings:
    """Open-loop swings under (51).

    Args:
        n_swings: swings simulated (one batch).
        max_duration: a swing is cut here if it has not fallen (counted as ``swings_not_fallen``).
        gate: fall / excitation gate on ``|alpha1|`` (rad).
        amplitudes, frequencies: multi-sine per input (paper: 3 sin 8t + 1.5 sin 40t V).
        alpha0: initial ``|alpha1|`` drawn uniformly in ``[-alpha0, alpha0]`` (rad).
        push_std: std of the initial ``alpha2`` push (rad/s).
        theta0: initial ``theta1`` uniform in ``[-theta0, theta0]``.
        log_dt: logging / excitation period (paper: 100 Hz).
        plant_dt: RK4 step.
        quantize: measure positions through the robot's encoders.
        position_noise_std: ``m + n`` standard deviations of white noise on the measured positions
            ``[theta1, alpha1]`` (before quantisation); the labels are differentiated from them, so this sets
            the label noise (default none: quantisation only).
        diff_half_width: the derivative stencil uses ``2 w`` samples (``w = 3``: 60 ms at 100 Hz).
    """

    n_swings: int = 80
    max_duration: float = 3.0
    gate: float = math.pi / 3
    amplitudes: tuple = ((3.0, 1.5),)
    frequencies: tuple = ((8.0, 40.0),)
    alpha0: float = 0.1
    push_std: float = 0.3
    theta0: float = 0.5
    log_dt: float = 0.01
    plant_dt: float = 0.001
    quantize: bool = True
    position_noise_std: tuple | None = None
    diff_half_width: int = 3

    def __post_init__(self) -> None:
        for name in ("n_swings", "max_duration", "gate", "log_dt", "plant_dt"):
            if not getattr(self, name) > 0:
                raise ValueError(f"data.collector.{name} must be > 0, got {getattr(self, name)}")

    def check_robot(self, name: str, m: int, n: int) -> None:
        """``ValueError`` unless these settings fit robot ``name`` (``m`` inputs, ``n`` unactuated)."""
        if self.position_noise_std is not None:
            check_noise_std([float(v) for v in self.position_noise_std], m, n)


@dataclass
class TrackingTrialsSettings:
    """The EIC baseline tracks ``Sinusoid(speed, A_y, period)`` for each ``A_y`` (one trial each).

    Args:
        amplitudes: ``A_y`` per trial (paper: 0.2 .. 0.5 m, seven trials).
        duration: seconds per trial (paper: about 7 s).
        speed, period: ``v_d`` and ``T_y`` (paper: 2 m/s, 3.5 s).
        speed_amplitude, speed_period: optional forward-speed modulation (see :class:`Sinusoid`), one value for
            every trial or a list with one per trial.
        dither_amplitudes, dither_frequencies: a multi-sine per input channel (``m`` lists, as
            :class:`MultiSineExcitation`) added to the EIC's command, closed-loop excitation; each trial
            starts at a random instant of it.
        dither_scale: the dither's scale per trial (one value or one per trial; 0 leaves a trial undithered).
        x0_std: perturbation of the initial state in paper coordinates (``2m+2n``).
        eic: EIC gains (any of k0, k1, k_p, k_d, eps) replacing the robot's own ``robot.eic_gains``.
        quantize: measure positions through the robot's sensor resolution.
        position_noise_std: white noise on the measured positions, as :class:`OpenLoopCollector`.
        diff_half_width: derivative stencil half width; the bikebot's slow roll (~4 rad/s) allows 10 samples
            (0.1 s), which cuts the noise of the differentiated accelerations ~3.6x against 6 samples.
    """

    amplitudes: tuple = (0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5)
    duration: float = 7.0
    speed: float = 2.0
    period: float = 3.5
    speed_amplitude: float | tuple = 0.0
    speed_period: float | tuple = 5.0
    dither_amplitudes: tuple | None = None
    dither_frequencies: tuple | None = None
    dither_scale: float | tuple = 1.0
    x0_std: tuple = (0.1, 0.1, 0.05, 0.05, 0.02, 0.02)
    eic: dict | None = None
    log_dt: float = 0.01
    plant_dt: float = 0.001
    quantize: bool = False
    position_noise_std: tuple | None = None
    diff_half_width: int = 5

    def __post_init__(self) -> None:
        if len(self.amplitudes) < 2:
            raise ValueError(f"data.collector.amplitudes needs >= 2 trials, got {self.amplitudes}")
        for name in ("duration", "speed", "period", "log_dt", "plant_dt"):
            if not getattr(self, name) > 0:
                raise ValueError(f"data.collector.{name} must be > 0, got {getattr(self, name)}")
        per_trial = {name: self.per_trial(name) for name in ("speed_amplitude", "speed_period", "dither_scale")}
        if not all(v > 0 for v in per_trial["speed_period"]):
            raise ValueError(f"data.collector.speed_period must be > 0, got {self.speed_period}")
        if (self.dither_amplitudes is None) != (self.dither_frequencies is None):
            raise ValueError("data.collector.dither_amplitudes and dither_frequencies go together, got "
                             f"{self.dither_amplitudes} and {self.dither_frequencies}")

    def check_robot(self, name: str, m: int, n: int) -> None:
        """``ValueError`` unless these settings fit robot ``name`` (``m`` inputs, ``n`` unactuated)."""
        if len(self.x0_std) != 2 * m + 2 * n:
            raise ValueError(f"data.collector.x0_std needs {2 * m + 2 * n} entries, got {len(self.x0_std)}")
        if self.dither_amplitudes is not None and len(self.dither_amplitudes) != m:
            raise ValueError(f"data.collector.dither_amplitudes has {len(self.dither_amplitudes)} channels, "
                             f"{name} has m={m} inputs")
        if self.position_noise_std is not None:
            check_noise_std([float(v) for v in self.position_noise_std], m, n)

    def per_trial(self, name: str) -> list[float]:
        """``name`` as one value per trial, a scalar broadcast; a list must have one entry per trial."""
        value = getattr(self, name)
        if isinstance(value, (int, float)):
            return [float(value)] * len(self.amplitudes)
        out = [float(v) for v in value]
        if len(out) != len(self.amplitudes):
            raise ValueError(f"data.collector.{name} has {len(out)} entries, amplitudes has "
                             f"{len(self.amplitudes)} trials; give one value or one per trial")
        return out
