# @package _global_
# Magnitudes are searched on a log scale (they span decades; the lower bounds stand for 'off').
# Table II's EIC cells on the bikebot twin; ranges: BIKEBOT_TWIN_RANGES in gpbal/robots/bikebot.py (with sources).
#   gpbal-calibrate -m calibration=bikebot
defaults:
  - /trajectory@cells.straight: straight
  - /trajectory@cells.sinusoid: sinusoid
  - /trajectory@cells.circle: circle
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: warm_tpe   # TPE; hydra.sweeper.sampler.prior=<study_summary JSON> continues it

robot: bikebot
twin:
  dist_tau: 0.5
hydra:
  sweeper:
    direction: minimize
    study_name: bikebot_twin
    n_trials: 10
    n_jobs: 1
    sampler:
      calibration: bikebot
      prior: null
      seed: 0
      n_startup_trials: 5
    params:
      +twin.h_b: interval(0.532, 0.6916)
      +twin.steer_offset: tag(log, interval(1e-4, 0.02))
      +twin.lag_s: tag(log, interval(0.002, 0.08))
      +twin.ud_dist_std: tag(log, interval(1e-4, 0.02))
      +twin.uf_dist_std: tag(log, interval(0.005, 0.5))
      +twin.alpha_dist_std: tag(log, interval(0.01, 1.0))
      +twin.alpha_bias_std: tag(log, interval(5e-4, 0.035))
      +twin.delay_s: choice(0.0, 0.02, 0.04)
      +twin.backlash: tag(log, interval(1e-4, 0.017))
      +twin.alpha_noise_std: tag(log, interval(1e-4, 0.005))
