defaults:
  - logger_schema
kind: wandb
mode: offline   # no network needed; 'wandb sync' the run directory later
