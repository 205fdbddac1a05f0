# python train.py robot=furuta data.n_train=800
defaults:
  - train_schema
  - robot: furuta
  - data: ${robot}
  - sim: default
  - gp: default
  - logger: wandb
  - paths: default
  - _self_

experiment: null
seed: 0

hydra:
  callbacks:
    output_dir:  # an unwritable hydra.run.dir / hydra.sweep.dir: one line, no traceback
      _target_: gpbal.pipeline.output_dir.OutputDirCheck
  run:
    dir: ${paths.log_dir}/train/${robot.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.sweep_dir}/train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    name: train
    chdir: false
