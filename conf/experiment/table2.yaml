# @package _global_
# Table II in simulation: python evaluate.py -m experiment=table2
defaults:
  - override /robot: bikebot
experiment: table2
gp:
  frame: heading
eval:
  n_runs: 32
  seeds: [0, 1, 2]
  duration: 20.0
controller:
  mpc:
    compile: true
hydra:
  sweeper:
    params:
      robot.mismatch: none,vendor_gap
      trajectory: straight,sinusoid,circle
      controller: eic,gpmpc,oracle
