# Exact GPs with ARD SE kernels, hyper-parameters by maximising the marginal likelihood (gpbal/gp).
# Every GPFitSettings field with its own default, listed so each can be overridden without a '+'
# (gp.fit.restarts=4); tests/test_defaults.py keeps the two equal, and the GP cache key ignores fields at their
# defaults, so listing one never retrains a cached GP;
# gp.frame (null: the robot's own, heading on the bikebot) is GPConfig's.
defaults:
  - /gp_schema@_here_
fit:                      # GPFitSettings (gpbal/gp/settings.py); an unknown key fails naming it
  optimizer: lbfgs        # L-BFGS alone matched Adam+L-BFGS on 24 synthetic fits in half the time
  lbfgs_max_iter: 30
  patience: 10
  seed: null              # null: the run's root seed (gpbal/config/seeds.py)
  max_iter: 500           # Adam epochs (optimizer: adam | adam+lbfgs)
  lr: 0.05
  lbfgs_inner_iter: 20
  lbfgs_lr: 1.0
  min_delta: 1.0e-06
  init_lengthscale: null  # null: 1 (standardised units)
  init_outputscale: 1.0
  init_noise: 0.05
  noise_lower_bound: 1.0e-06
  jitter: [1.0e-06, 1.0e-04, 1.0e-02]
  restarts: 4             # marginal-likelihood starts (docs/results/fit_default.md: the measured default)
  restart_epochs: 3
  restart_lengthscale_range: [0.3, 30.0]
  progress_bar: true
  num_threads: 1          # the fit's ops are small: extra threads only wait on each other
  prior: none             # none: maximum likelihood; saas: MAP under half-Cauchy priors on 1 / lengthscale^2
  prior_scale: 0.1        # saas's half-Cauchy scale tau (standardised inputs)
  mode_starts: true       # also start from every input on / off pattern (2^d, capped)
  max_mode_starts: 16
  off_lengthscale: 1000.0 # an "off" input's start (standardised)
  screen_n: 300           # screen the starts on a seeded subset of this many points (null: all N)
  screen_keep: 2          # starts continued on all N after a subset screening
