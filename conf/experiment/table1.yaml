# @package _global_
# Table I in simulation (Furuta): 2 plants x 2 trajectories x 3 controllers, 96 runs x 10 s per point.
defaults:
  - override /robot: furuta
experiment: table1
eval:
  n_runs: 32
  seeds: [0, 1, 2]
  duration: 10.0
  figures: true
hydra:
  sweeper:
    params:
      robot.mismatch: none,vendor_gap
      trajectory: composite_sine,square_wave
      controller: eic,gpmpc,oracle
