# Cart-pole open-loop swings under a multi-sine voltage while |alpha| <= pi/3, as the Furuta's (conf/data/furuta.yaml)
defaults:
  - data_schema
collector:
  _target_: gpbal.data.collect.OpenLoopCollector
  n_swings: 160         # the pole falls in ~0.5 s (unstable pole 4.8 rad/s): twice the Furuta's swings
  max_duration: 3.0
  gate: 1.0471975511965976
  amplitudes: [[3.0, 1.5]]
  frequencies: [[8.0, 40.0]]
  alpha0: 0.1
  push_std: 0.3
  theta0: 0.1
  log_dt: 0.01
  quantize: true
seed: 0
n_train: 800
n_test: 400
