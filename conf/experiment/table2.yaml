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
  duration: 10.0    # 96 runs x 10 s per point; 20 s GP points take ~2x longer (see README)
hydra:
  sweeper:
    params:
      robot.mismatch: none,vendor_gap
      trajectory: straight,sinusoid,circle
      controller: eic,gpmpc,oracle
