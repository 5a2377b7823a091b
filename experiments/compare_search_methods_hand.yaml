# Issue 18's search methods on the hand, each at three budgets: the real Leap Motion grab (2 cameras, 10 Hz,
# 30 frames, 2 steps per DOF off the true first pose), the paper's flexion (2 cameras, 60 frames) and smooth
# random motion (3 cameras, 60 frames), one seed per cell, one run at a time. About 25 minutes on the 2-core machine:
#   silenv compare experiments/compare_search_methods_hand.yaml --workers 1 --out runs/compare_search_methods_hand
name: Search methods on the hand
base:
  scene: hand
  resolution: 80x60
grid:
  method:
    - {label: greedy (paper), optimizer: hierarchical-greedy, preset: paper}
    - {label: greedy (spend), optimizer: hierarchical-greedy, preset: spend}
    - {label: CMA-ES, optimizer: cma-es}
    - {label: PSO, optimizer: pso}
    - {label: PSO (FORTH), optimizer: pso, preset: forth}
    - {label: PSO (FORTH by levels), optimizer: pso, preset: forth-hierarchical}
    - {label: NGOpt, optimizer: "nevergrad:NGOpt"}
    - {label: annealed PF, optimizer: annealed-pf}
    - {label: annealed PF (partitioned), optimizer: annealed-pf, preset: partitioned}
    - {label: staged search, optimizer: staged-search}
  renders_per_frame: [150, 600, 1600]
  motion:
    - label: Leap grab, 2 cameras
      cameras: 2
      sequence: leap:$SILENV_DATA/hand/leap_grab.json
      fps: 10
      frames: 30
      init_noise: 2.0
    - label: flexion, 2 cameras
      cameras: 2
      sequence: flexion
      frames: 60
    - label: random, 3 cameras
      cameras: 3
      sequence: random
      frames: 60
seeds: 1
