# Exact GPs with ARD SE kernels, hyper-parameters by maximising the marginal likelihood (gpbal/gp).
defaults:
  - gp_schema
fit:                      # GPFitSettings (gpbal/gp/settings.py); an unknown key fails naming it
  optimizer: lbfgs        # L-BFGS alone matched Adam+L-BFGS on 24 synthetic fits in half the time
  lbfgs_max_iter: 30
  patience: 10
  seed: null              # null: the run's root seed (gpbal/config/seeds.py)
  progress_bar: true
  num_threads: 1          # small ops are 10-25x slower with 2 threads on a loaded 2-core machine
frame: none               # none | heading (the bikebot's rotation symmetry, DESIGN.md §4)
