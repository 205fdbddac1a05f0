# @package _global_
# Table I in simulation: python evaluate.py -m experiment=table1
# then: python -m gpbal.compare multirun/table1/<time>
defaults:
  - override /robot: furuta
experiment: table1
eval:
  n_runs: 32
  seeds: [0, 1, 2]
  duration: 10.0    # 96 runs x 10 s per point; 20 s GP points take ~2x longer (see README)
  figures: true
hydra:
  sweeper:
    params:
      robot.mismatch: none,vendor_gap
      trajectory: composite_sine,square_wave
      controller: eic,gpmpc,oracle
