# @package _global_
# Table II in simulation (bikebot, heading-frame GPs): 2 plants x 3 trajectories x 3 controllers, 96 runs x 10 s.
defaults:
  - override /robot: bikebot
experiment: table2
eval:
  n_runs: 32
  seeds: [0, 1, 2]
  duration: 10.0
hydra:
  sweeper:
    params:
      robot.mismatch: none,vendor_gap
      trajectory: straight,sinusoid,circle
      controller: eic,gpmpc,oracle
