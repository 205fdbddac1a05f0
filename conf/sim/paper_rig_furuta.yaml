# The Furuta twin's sensing (with robot.mismatch=paper_rig): sim=hardware's 1 kHz quantised encoders, with the
# velocity filter's cut-off the calibration chose (docs/results/twin_calibration.md).
defaults:
  - hardware
  - _self_
encoder:
  cutoff: 100.0   # the second study's best, 100.2 rad/s
