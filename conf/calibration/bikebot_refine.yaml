# @package _global_
# A local refinement of calibration=bikebot: the five effects that move the EIC's Table II row (the IMU roll bias,
# the speed-loop error, the roll disturbance, the steering lag, the mass centre), in sub-ranges of their physical
# ranges around the best point so far; the effects that move nothing measurable (docs/results/twin_round3.md:
# backlash, steering offset, steering noise) and the ones that fell the EIC (delay, IMU noise) are held at the
# paper_rig preset's values (single-value choices). Start it at a candidate:
#   gpbal-calibrate -m calibration=bikebot_refine 'hydra.sweeper.sampler.enqueue=[{}]'   ([{}]: the preset itself)
defaults:
  - bikebot
  - _self_

hydra:
  sweeper:
    study_name: bikebot_twin_refine
    n_trials: 40
    sampler:
      calibration: bikebot_refine
    params:
      +twin.h_b: interval(0.532, 0.6916)
      +twin.lag_s: tag(log, interval(0.002, 0.02))
      +twin.uf_dist_std: tag(log, interval(0.1, 0.5))
      +twin.alpha_dist_std: tag(log, interval(0.03, 0.3))
      +twin.alpha_bias_std: tag(log, interval(0.01, 0.035))
      +twin.steer_offset: choice(1.81e-4)
      +twin.ud_dist_std: choice(8.49e-4)
      +twin.backlash: choice(5.62e-3)
      +twin.alpha_noise_std: choice(1.01e-4)
      +twin.delay_s: choice(0.0)
