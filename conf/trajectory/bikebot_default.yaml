defaults:
  - circle
