# Experiment tracking: wandb in offline mode (nothing leaves the machine; `wandb sync <run>/wandb/
# offline-run-*` uploads later) plus a CSV log that is always written (metrics.csv in the run
# folder). Every value is the schema's default: `TrackingConfig` in navhrl/config/__init__.py.
