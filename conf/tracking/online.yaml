# wandb online: metrics and figures are uploaded as the run goes (needs `wandb login`).
defaults:
  - offline
  - _self_
mode: online
