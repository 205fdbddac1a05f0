# python evaluate.py robot=furuta controller=eic trajectory=composite_sine eval.n_runs=8 logger=none
defaults:
  - evaluate_schema
  - robot: furuta
  - data: ${robot}
  - controller: eic
  - trajectory: ${robot}_default
  - sim: default
  - gp: default
  - logger: wandb
  - paths: default
  - _self_
  - experiment: null   # experiment=table1 | table2: a sweep preset, merged last (@package _global_)

checkpoint: null
experiment: null
seed: 0

hydra:
  callbacks:
    output_dir:  # an unwritable hydra.run.dir / hydra.sweep.dir: one line, no traceback
      _target_: gpbal.pipeline.output_dir.OutputDirCheck
  run:
    dir: ${paths.log_dir}/evaluate/${robot.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.sweep_dir}/${gpbal.or:${experiment},evaluate}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${gpbal.dirname:${hydra.job.override_dirname}}  # long names end in a hash
  job:
    name: evaluate
    chdir: false
    config:
      override_dirname:  # a point's directory is named by what makes it a point: not where a sweep writes
        # (paths.*, which would also nest directories at its slashes), how many workers run it, or the tracker
        exclude_keys: [experiment, logger, eval.progress, logger.entity, logger.project, logger.mode, logger.group,
                       logger.tags, logger.name, logger.notes, paths.root_dir, paths.log_dir, paths.sweep_dir,
                       paths.cache_dir, hydra.launcher.n_jobs]
