defaults:
  - cartpole_sine
