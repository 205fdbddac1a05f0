# @package _global_
# Where learning pays: the Furuta's plant swept over a continuous gap g that scales the vendor-gap departure
# (gearbox efficiency, J_eq, B_eq; robot.gap, gpbal/robots/base.py), GPs retrained on each plant's own data
# (the GP cache key includes the gap), Gauss-Newton MPC (controller=gpmpc_gn):
#   python evaluate.py -m experiment=mismatch
#   python evaluate.py -m experiment=mismatch controller=gpmpc_gn controller.robust.enabled=true \
#       controller.name=gpmpc_robust hydra.sweep.dir=<the first sweep's directory>/robust
#   python -m gpbal.compare multirun/mismatch/<time>      # mismatch.md, mismatch.csv, fig_mismatch_*.png
# Coulomb friction and actuation delay are axes of their own: add e.g. +robot.plant.tau_c=0,0.01 or
# +robot.plant.delay_s=0,0.02 to the command line.
defaults:
  - override /robot: furuta
experiment: mismatch
robot:
  mismatch: vendor_gap
eval:
  n_runs: 32
  seeds: [0, 1]
  duration: 10.0
  figures: false
  theorem1: false
hydra:
  sweeper:
    params:
      robot.gap: 0,0.25,0.5,0.75,1.0,1.25,1.5
      trajectory: composite_sine,square_wave
      controller: eic,gpmpc_gn,oracle
