# Phase-separated exploration (Section 4.1 / 5.2).
turning_frames: 8000        # frames of rotations on the spot -> place-cell network (paper: 8000)
forward_frames: 10000       # frames of forward runs -> head-direction network (paper: 10000)
random_walk_frames: 8000    # plain RatLab walk for the baseline of Figure 6a (0: skip)
robots: 64                  # explorers rendered in parallel (does not change the statistics)
seed: 0                     # same seed, same frames
speed: 0.4                  # distance per frame while moving
wall_offset: 1.0            # keep this far from walls and obstacles (RatLab: 5; 1 lets the place
                            # cells see the poses the navigating robot reaches, body radius 0.5)
run_steps: [10, 60]         # forward run length range (frames)
turn_deg: [360.0, 720.0]    # total rotation of a turning phase (deg, either direction): every
                            # heading at every turning position
turn_rate_deg: 90.0         # rotation per frame while turning (the paper gives none). SFA charges
                            # a response by its change per frame: cos(heading) costs
                            # 2(1 - cos w) of its variance, 0.02 at w = 8 deg, 2 at 90 deg, while
                            # a function of position costs 0 within a turn (docs/navigation.md)
heading_jitter_deg: 1.0     # heading drift per frame during a forward run ("nearly constant")
momentum: 0.55              # RatLab walk: v = normalize(0.55 v_prev + 0.45 n) * speed
arc_deg: 320.0              # RatLab walk: n within +-160 deg of the heading
