# SLURM through Hydra's submitit launcher, one job per sweep point:
#   navhrl -m experiment=paper_comparison hydra/launcher=cluster hydra.launcher.partition=<p>
# Every value can be overridden on the command line (hydra.launcher.<key>=...).
defaults:
  - submitit_slurm
timeout_min: 720            # a paper-scale navigation run takes hours on a few cores
cpus_per_task: 4
mem_gb: 16
tasks_per_node: 1
array_parallelism: 40       # at most this many jobs of the sweep at once
setup: ["export OMP_NUM_THREADS=4"]
