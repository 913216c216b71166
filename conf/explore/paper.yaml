# Phase-separated exploration (Section 4.1 / 5.2).
turning_frames: 8000        # frames of rotations on the spot -> place-cell network (paper: 8000)
forward_frames: 10000       # frames of forward runs -> head-direction network (paper: 10000)
random_walk_frames: 8000    # plain RatLab walk for the baseline of Figure 6a (0: skip)
robots: 64                  # explorers rendered in parallel (does not change the statistics)
seed: 0                     # same seed, same frames
speed: 0.4                  # distance per frame while moving
wall_offset: 5.0            # RatLab's wall_offset: keep this far from walls and obstacles
run_steps: [10, 60]         # forward run length range (frames)
turn_deg: [180.0, 360.0]    # total rotation of a turning phase (deg, either direction)
turn_rate_deg: 8.0          # rotation per frame while turning
heading_jitter_deg: 1.0     # heading drift per frame during a forward run ("nearly constant")
momentum: 0.55              # RatLab walk: v = normalize(0.55 v_prev + 0.45 n) * speed
arc_deg: 320.0              # RatLab walk: n within +-160 deg of the heading
