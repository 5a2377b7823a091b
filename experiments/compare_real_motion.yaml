# The six optimisers (and nevergrad's NGOpt) on real motion: a Leap Motion grab (hand) and a CMU capture
# (body), at two budgets, three seeds, each run starting 2 steps per DOF off the true first pose.
#   silenv compare experiments/compare_real_motion.yaml --out runs/compare_real_motion
# About 2.5 minutes on 2 cores. $SILENV_DATA defaults to the shared data folder beside the repository.
name: Optimisers on real motion
base:
  resolution: 80x60
  cameras: 2
  fps: 10
  frames: 30
  init_noise: 2.0
grid:
  optimizer:
    - hierarchical-greedy
    - coordinate-descent
    - cma-es
    - pso
    - nelder-mead
    - random-search
    - nevergrad:NGOpt
  motion:
    - label: hand, Leap grab
      scene: hand
      sequence: leap:$SILENV_DATA/hand/leap_grab.json
    - label: body, CMU 13_26 wave
      scene: body
      cameras: 3
      sequence: bvh:$SILENV_DATA/mocap/cmu_13_26_direct_traffic_wave.bvh
      start_s: 2.0
  renders_per_frame: [60, 150]
seeds: 3
