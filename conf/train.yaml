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
    subdir: ${hydra.job.num}_${gpbal.dirname:${hydra.job.override_dirname}}  # long names end in a hash
  job:
    name: train
    chdir: false
    config:
      override_dirname:  # as evaluate.yaml's: where a sweep writes and the tracker do not name a point
        exclude_keys: [logger, logger.entity, logger.project, logger.mode, logger.group, logger.tags, logger.name,
                       logger.notes, paths.root_dir, paths.log_dir, paths.sweep_dir, paths.cache_dir,
                       hydra.launcher.n_jobs]
