# No wandb: only the CSV log (metrics.csv in the run folder).
defaults:
  - offline
  - _self_
mode: disabled
