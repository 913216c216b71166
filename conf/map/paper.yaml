# Topological maps (Section 4.2 / 5.3): GWR networks over the cell activities.
nodes: 14                  # PC-GWR size: the number of subgoals (paper: 14; ablation: 6 / 30)
hd_nodes: 36               # HD-GWR size (paper: 36, i.e. 10 deg steps)
max_fits: 40               # budget of the search over a_T that hits a map size exactly
subsample: 2               # feed every n-th exploration frame (consecutive frames are near copies)
seed: 0                    # GWR initial nodes and sample order
normalise: unit            # cells -> GWR input: none | zscore | unit (z-score, then unit length;
                           # tames the heavy-tailed ICA outputs: HD error 37 -> 13 deg, see issue 4)
hd_frames: all             # HD-GWR training frames: all (turning + forward, as the PC-GWR: each turn
                           # sweeps 360-720 deg on the spot, so every place is seen at all headings)
                           # or forward (the HD network's forward runs: headings uneven, 228-459
                           # frames per 30 deg at paper scale). Median error on a validation split
                           # of the training frames (forward / turning val frames, 3 seeds): laptop
                           # 23.1 / 18.0 -> 14.7 / 14.9 deg, paper 13.6 / 15.9 -> 13.4 / 15.7 deg;
                           # held-out grid (paper, seeds 0/1/2): 14.7 / 15.1 / no 36-node map in
                           # 40 fits -> 13.9 / 14.9 / 14.8 deg (more samples: the search is robust)
hd_projection: 0           # HD-GWR input: 0 = the normalised HD cells; k > 0 = their k directions
                           # that change most within a turn on the spot relative to within a
                           # straight run (unsupervised: the exploration's phases, no pose),
                           # standardised and scaled to unit length again. With 2: a ring of 36
                           # nodes (as the paper's Figure 7b), median error 9.3 -> 6.5 deg
                           # (docs/findings.md); needs hd_frames=all
# GWR constants (Marsland et al. 2002; Section 3.3). a_T is chosen by the size search.
gwr:
  h_T: 0.1                 # firing threshold: insert only at well-trained (habituated) winners
  eps_b: 0.1               # winner learning rate
  eps_n: 0.01              # neighbour learning rate
  tau_b: 0.3               # habituation rate of the winner
  tau_n: 0.1               # habituation rate of its neighbours
  alpha: 1.05              # habituation constant
  h_0: 1.0                 # initial firing counter
  S: 1.0                   # stimulus strength
  a_max: 100               # edges older than this are removed
  max_epochs: 5            # passes over the data
  activity: paper          # exp(-||x - w|| / (2 delta^2)); see navhrl/modules/gwr.py
# HD-GWR only: GWR constants that replace those of `gwr` above (the PC-GWR keeps `gwr`), e.g.
# {max_epochs: 20}. None by default: training the HD-GWR to convergence (max_epochs 20; the tol
# rule stops it after 8-15 epochs) gave 13.3 / 15.8 -> 12.4 / 15.2 deg on the validation split
# (2 seeds, within their spread) but no gain on the held-out grid
# (paper, seeds 0/1/2: 13.9 / 14.9 / 14.8 -> 14.9 / 14.9 / 14.7 deg)
hd_gwr: {}
