# navhrl: the whole pipeline's configuration. Every group has its own folder under conf/.
# Run `navhrl --cfg job` to print the composed config, `navhrl --help` for the groups.
defaults:
  - navhrl_schema          # typed schema (navhrl/config.py): typos in keys are errors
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

# which pipeline stage to run: all (explore -> cells -> maps -> navigate -> report), or one of
# explore, cells, maps, navigate, report; each loads what the earlier ones cached
stage: all
# torch device for rendering and learning: cpu, cuda, cuda:1, ...
device: cpu
# torch CPU threads per job (null: torch's default); in a local parallel sweep, cores / jobs
threads: null
# global seed (stages derive their own seeds from it where they have none)
seed: 0
# show progress bars
progress: true

# RatLab's camera (Section 5.1): a 320 x 40 RGB panorama, 320 deg horizontal field of view
camera:
  camera_height: 3.0        # eye height above the floor (walls are 10 high)
  width: 320                # one column per degree
  height: 40                # rows
  fov_h: 320.0              # horizontal field of view (deg)
  fov_v: 40.0               # vertical field of view of each column's perspective camera (deg)
  texture_seed: 0           # seed of the procedural textures
  texels_per_unit: 6.4      # wall texture resolution (texels per world unit)
  floor_texels_per_unit: 4.0
  wall_landmarks: 0.0       # colour patches along the walls (0: none): the place along a wall is
                            # visible (south wall bands and north checkerboard repeat along x)

# the navigation task (Section 5.4.1)
env:
  step_size: 0.2            # distance moved per compass action
  body_radius: 0.5          # closer than this to a wall or obstacle is a collision (the start
                            # and target must lie farther than this from every wall)
  max_steps: 1000           # episode length limit
  target_radius: 2.0        # the target counts as reached within this distance
  goal_reward: 2.0          # extrinsic reward at the target (ends the episode)
  collision_reward: -1.0    # extrinsic reward on collision (ends the episode)

paths:
  cache_dir: outputs/cache  # datasets, encoders, maps and agents shared between runs
  rebuild_damaged: false    # true: a damaged dataset, network, map or pose-grid cache is moved
                            # aside as <name>.damaged and built again (false: the run stops and
                            # names the file; agent checkpoints fall back to an intact one)

# stage=all: what it trains and reports
pipeline:
  baseline_agent: ddqn      # conf/agent/<name>.yaml trained next to `agent` for comparison
                            # (the main agent's values with that file's changes; null: none)
  parallel: true            # with half of `threads` (or of the cores) each: build the pose-grid
                            # cache in a second process while the maps are fitted (its log:
                            # maps/pose_cache.log), and train the baseline beside the main agent
                            # (its log: navigate-<kind>/navigate.log)

hydra:
  run:
    dir: outputs/runs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
