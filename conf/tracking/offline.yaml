# Experiment tracking: wandb in offline mode (nothing leaves the machine; `wandb sync <run>/wandb/
# offline-run-*` uploads later) plus a CSV log that is always written (metrics.csv in the run folder).
mode: offline               # offline | online | disabled (CSV only)
project: navhrl             # wandb project
entity: null                # wandb entity (team or user); null: your default
group: null                 # wandb group; null: the sweep folder's name in multirun, else none
tags: []                    # extra wandb tags
