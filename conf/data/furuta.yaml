# Furuta open-loop swings under (51): V = 3 sin 8t + 1.5 sin 40t while |alpha| <= pi/3 (DESIGN.md §4)
defaults:
  - data_schema
collector:
  _target_: gpbal.data.collect.OpenLoopCollector
  n_swings: 80
  max_duration: 3.0
  gate: 1.0471975511965976
  amplitudes: [[3.0, 1.5]]
  frequencies: [[8.0, 40.0]]
  alpha0: 0.1
  push_std: 0.3
  theta0: 0.5
  log_dt: 0.01
  quantize: true
  # white noise (rad) on the logged theta, alpha before differentiation; null: encoder quantisation only.
  # The Fig. 10 sweeps set 0.003 (about 2 counts of the 4096-count encoders): see conf/experiment/fig10a.yaml
  position_noise_std: null
seed: 0
n_train: 800
n_test: 400
