# @package _global_
# Magnitudes are searched on a log scale (they span decades; the lower bounds stand for 'off').
# Table I's EIC cells on the Furuta twin; ranges: FURUTA_TWIN_RANGES in gpbal/robots/furuta.py (with sources).
#   gpbal-calibrate -m calibration=furuta
# Left out of the search: a one-sample actuation delay (with it the EIC's alpha RMSE is 14 deg on the composite
# sine, 9x the paper's: docs/results.md, "Where learning pays"), the deadzone (below the Coulomb friction's own
# stiction voltage, tau_c R_m / (eta k_g k_t) ~ 0.5 V at tau_c = 0.08, it duplicates tau_c).
defaults:
  - /trajectory@cells.composite_sine: composite_sine
  - /trajectory@cells.square_wave: square_wave
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: warm_tpe   # TPE; hydra.sweeper.sampler.prior=<study_summary JSON> continues it

robot: furuta
twin:
  dist_tau: 0.2
hydra:
  sweeper:
    direction: minimize
    study_name: furuta_twin
    n_trials: 12
    n_jobs: 1
    sampler:
      calibration: furuta
      prior: null
      seed: 0
      n_startup_trials: 5
    params:
      +twin.eta: interval(0.55, 1.0)
      +twin.J_eq: tag(log, interval(1e-5, 0.00208))
      +twin.B_eq: tag(log, interval(1e-4, 0.015))
      +twin.tau_c: tag(log, interval(1e-3, 0.08))
      +twin.u_max: interval(5.0, 10.0)
      +twin.ud_dist_std: tag(log, interval(0.005, 0.5))
      +twin.alpha_dist_std: tag(log, interval(0.01, 2.0))
      +twin.alpha_bias_std: tag(log, interval(1e-4, 0.009))
      +twin.stiction: tag(log, interval(0.01, 0.6))
      +twin.backlash: tag(log, interval(1e-4, 0.0087))
      +encoder.cutoff: tag(log, interval(50.0, 630.0))
