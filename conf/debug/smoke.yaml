# @package _global_
# A tiny run of every stage: seconds, not minutes (CI runs the pipeline through this).
explore:
  turning_frames: 200
  forward_frames: 200
  random_walk_frames: 100
  robots: 8
progress: false
