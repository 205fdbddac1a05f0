# Sensing as on the rig: encoders quantise the positions, velocities are differentiated at the 1 kHz servo
# rate with a first-order filter (the default encoder differentiates once per 20 ms control step).
defaults:
  - default
  - _self_
sensor: encoder
encoder:
  rate: 1000.0
