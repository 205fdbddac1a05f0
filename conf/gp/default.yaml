# Exact GPs with ARD SE kernels, hyper-parameters by maximising the marginal likelihood (gpbal/gp).
# The values are GPFitSettings' own defaults, listed so they can be overridden (gp.fit.patience=20);
# gp.frame (null: the robot's own, heading on the bikebot) is GPConfig's.
defaults:
  - gp_schema
fit:                      # GPFitSettings (gpbal/gp/settings.py); an unknown key fails naming it
  optimizer: lbfgs        # L-BFGS alone matched Adam+L-BFGS on 24 synthetic fits in half the time
  lbfgs_max_iter: 30
  patience: 10
  seed: null              # null: the run's root seed (gpbal/config/seeds.py)
  progress_bar: true
  num_threads: 1          # the fit's ops are small: extra threads only wait on each other
