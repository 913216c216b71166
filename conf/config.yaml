# navhrl: the whole pipeline's configuration. Every group has its own folder under conf/.
# Run `navhrl --cfg job` to print the composed config, `navhrl --help` for the groups.
defaults:
  - navhrl_schema          # typed schema (navhrl/config/): typos in keys are errors
  - world: two_boxes       # layout of the arena (conf/world/*.yaml)
  - explore: paper         # exploration dataset (Section 5.2: 8000 turning + 10000 forward frames)
  - encoder: ratlab        # place/HD-cell networks: hierarchical SFA + ICA (Section 4.1)
  - map: paper             # PC-GWR (14 nodes) and HD-GWR (36 nodes) topological maps (Section 4.2)
  - agent: hrl             # navigation agent: hrl (hierarchical D-DQN) or ddqn (flat baseline)
  - tracking: offline      # wandb offline + CSV (conf/tracking/*.yaml: offline, online, disabled)
  - _self_
  - experiment: laptop     # scale: laptop (12-31 min on 2 cores) or paper (the paper's sizes)
  - paradigm: null         # a sweep's agent + map size: hrl6, hrl14, hrl30, ddqn (conf/paradigm/)
  - ablation: null         # the default recipe minus one of its changes (conf/ablation/)
  - optional debug: null   # `debug=smoke` shrinks every stage for a quick end-to-end run

# Every setting's default is in the schema (navhrl/config/, one commented field each); the groups
# above select and change them. The agent's seed follows the global one:
agent:
  seed: ${seed}

hydra:
  run:
    dir: outputs/runs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
