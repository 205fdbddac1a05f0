# The hardware twin's calibration (gpbal/calibrate.py, gpbal/calibration.py): EIC runs only, on every EIC cell of the
# paper's table for the robot; calibration=furuta | bikebot holds the cells and the Optuna search space.
defaults:
  - calibration: furuta
  - _self_

# Runs per cell and trial: the evaluation's size (eval.n_runs=32 x 3 seeds = 96 runs per cell), so the fall check
# (any fall is a hard penalty) sees what the evaluation will; a batch of 96 costs about what one of 8 does. The
# seeds (the initial states, and the rig's disturbances, bias and noise) are not the evaluation's [0, 1, 2]: the
# twin is checked on realisations the calibration has not seen.
n_runs: 32
duration: 10.0     # seconds per run
seeds: [10, 11, 12]
sensor: encoder    # sim=hardware's sensor: quantised positions, velocities filtered at the 1 kHz servo rate
encoder:
  rate: 1000.0
base: none         # the plant a trial's parameters apply to: the vendor model, so a trial's twin is its twin.*
twin: {}           # the twin's parameters (robot.plant overrides); the sweep sets them, paper_rig keeps the best

hydra:
  run:
    dir: outputs/calibrate/${robot}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/calibrate/${robot}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
