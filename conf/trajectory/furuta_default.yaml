defaults:
  - composite_sine
