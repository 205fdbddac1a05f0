# Bikebot: the EIC tracks X_d = 2t, Y_d = A_y sin(2 pi t / 3.5), A_y = 0.2 .. 0.5 m, seven trials of 7 s
defaults:
  - data_schema
collector:
  _target_: gpbal.data.collect.TrackingTrialsCollector
  amplitudes: [0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5]
  duration: 7.0
  speed: 2.0
  period: 3.5
  # Departure from the paper's constant 2 m/s: at constant speed the X acceleration stays at noise level
  # (gp_theta X_ddot held-out R2 0.82); a +-0.3 m/s speed modulation (period 5 s) excites it.
  speed_amplitude: 0.3
  speed_period: 5.0
  x0_std: [0.1, 0.1, 0.05, 0.05, 0.02, 0.02]
  eic: ${robot.eic_gains}
  log_dt: 0.01
  quantize: true    # measured through the robot's sensor resolution (0.1 mm, 0.2 mrad)
seed: 0
n_train: 800
n_test: 400
