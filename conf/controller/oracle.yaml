# The learning controller with the plant's own analytic model in place of the GPs: separates model error
# from formulation error.
defaults:
  - gpmpc
  - _self_
name: oracle
model: oracle
