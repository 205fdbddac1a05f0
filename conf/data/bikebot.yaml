# Bikebot: the EIC tracks X_d = 2t, Y_d = A_y sin(2 pi t / 3.5), A_y = 0.2 .. 0.5 m, seven trials of 7 s
# (the paper's protocol), plus seven trials with A_y = 0 .. 0.3 m and a dither on the drive (below).
defaults:
  - data_schema
collector:
  _target_: gpbal.data.collect.TrackingTrialsCollector
  amplitudes: [0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3]
  duration: 7.0
  speed: 2.0
  period: 3.5
  # Departure from the paper's constant 2 m/s: at constant speed the X acceleration stays at noise level
  # (gp_theta X_ddot held-out R2 0.82); a +-0.3 m/s speed modulation (period 5 s) excites it.
  speed_amplitude: [0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0, 0, 0, 0, 0, 0, 0]
  speed_period: 5.0
  # Departure: closed-loop excitation of the drive on the second seven trials. On the paper's trials alone the
  # EIC's u_f stays within +-0.83 m/s^2, while the MPC's catch-up on the circle plans 2.0-2.4; there the GPs
  # extrapolate (sigma_alpha 0.035 -> 111) and 64/96 circle runs fell. Modulating the reference speed instead
  # makes the EIC saturate its steering and fall (A_y >= 0.2 at +-0.3 m/s over 1 s); a dither added to its
  # drive command does not: no falls on seeds 0-3, u_f 1-99 % within +-2.2. Dithered trials with A_y >= 0.35
  # saturate the steering too (3-4 of 14 trials fell), hence A_y = 0 .. 0.3 there.
  dither_amplitudes: [[0.0], [1.5, 0.8]]     # per input channel [u_d, u_f], m/s^2 on the drive
  dither_frequencies: [[1.0], [3.0, 7.0]]    # rad/s
  dither_scale: [0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1]
  x0_std: [0.1, 0.1, 0.05, 0.05, 0.02, 0.02]
  eic: ${robot.eic_gains}
  log_dt: 0.01
  quantize: true    # measured through the robot's sensor resolution (0.1 mm, 0.2 mrad)
seed: 0
n_train: 800
n_test: 400
