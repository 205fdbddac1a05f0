# @package _global_
# Fig. 10(a) in simulation: learning curves of the closed-loop error in the training-set size N (Furuta,
# composite sine). Nested training sets: for each draw (data.split_seed) the N points are the first N of one
# random order of the pool's training swings, so N = 50 ... 1600 only adds data; 8 draws make the band.
# Two arms: gp.hypers=fit (the default fit: marginal likelihood from 4 random starts and every input on / off
# pattern, screened on 300 points; docs/results/fit_default.md) and gp.hypers=fixed (the N = 400, draw-0 GP's
# hyper-parameters for every point: the effect of the data alone). With the default fit that reference GP's
# gp_theta has theta_dot / alpha_dot OFF, the mode the physics supports and the better likelihood (0.31926
# against 0.31969 nats per datum): a fixed-"off" arm. Four random starts alone (the ML arm of the results before
# the default changed: add gp.fit.mode_starts=false gp.fit.screen_n=null) end with them ON (standardised
# lengthscales 37 / 26, swing 0.24 / 0.35 output std; TrainedGP.input_modes): a fixed-"on" arm.
# Beyond the paper, the inputs-off arm: add robot.gp_theta_inputs=[alpha,alpha_ddot] (gp_theta without theta_dot /
# alpha_dot by construction; docs/results/fig10a_arms.md).
# Each point: 16 initial conditions, two periods of the reference (the second is the steady window).
# Beyond the paper, the closed-loop-data arm (covariate shift; docs/results/fig10a_closed_loop.md): add
# data.closed_loop.fraction=0.5: of the N points, N/2 are the draw's first open-loop points, N/2 are drawn from
# 4 closed-loop runs (seed 1000, apart from eval.seeds) of the GP-MPC fitted on those N/2 alone, on this reference.
# Those samples get their own 400 ms stencil (data.closed_loop.diff_half_width=20), inputs averaged as their labels
# are (data.closed_loop.pairs=filtered) and their own noise level (data.closed_loop.noise=fit) on the first fit's
# kernel (data.closed_loop.hypers=first): the step's defaults, docs/results/fig10a_arms.md.
#   python evaluate.py -m experiment=fig10a hydra/launcher=joblib hydra.launcher.n_jobs=2
#   python evaluate.py experiment=fig10a controller=eic hydra.run.dir=<sweep dir>/eic    (the EIC's point)
#   python -m gpbal.compare <sweep dir>
defaults:
  - override /robot: furuta
  - override /controller: gpmpc
  - override /trajectory: composite_sine
experiment: fig10a
robot:
  mpc:
    solver:  # the Furuta's one-iteration Gauss-Newton (conf/robot/furuta.yaml)
      gradient: autograd  # the full cost (33), tr(Q Sigma) included, as its results in docs/results.md were run
data:
  n_test: 1000
  collector:
    n_swings: 300                                # 7814 samples; the 70 % training swings hold ~5500
    position_noise_std: [0.0030680, 0.0030680]   # 2 counts of the 4096-count encoders, on top of quantisation
  closed_loop:  # off unless fraction > 0 (gpbal.data.closed_loop_settings.ClosedLoopData)
    duration: 12.566370614359172  # as eval.duration, two periods: ~1250 samples per run at the pool's 100 Hz
gp:
  reference_n_train: 400
eval:
  n_runs: 16
  seeds: [0]
  duration: 12.566370614359172   # two periods of sin(t)
  steady_fraction: 0.5
  theorem1: true
hydra:
  sweeper:
    params:
      gp.hypers: fit,fixed
      data.split_seed: range(8)
      data.n_train: 50,100,200,400,800,1600
