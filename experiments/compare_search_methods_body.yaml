# Issue 18's search methods on real body motion, each at four budgets: three CMU captures, 3 cameras, 80x60,
# 10 Hz, 30 frames, each run starting 2 steps per DOF off the true first pose (the README's Results settings),
# one seed per cell, one run at a time (honest frames per second). About 35 minutes on the 2-core machine:
#   silenv compare experiments/compare_search_methods_body.yaml --workers 1 --out runs/compare_search_methods_body
# The partitioned searches visit the body's kinematic chains (root, trunk, head, each arm and leg) one at a time.
name: Search methods on real body motion
base:
  scene: body
  cameras: 3
  resolution: 80x60
  fps: 10
  frames: 30
  init_noise: 2.0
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
  renders_per_frame: [150, 600, 1600, 4000]
  motion:
    - label: CMU 13_26 wave, from 2 s
      sequence: bvh:$SILENV_DATA/mocap/cmu_13_26_direct_traffic_wave.bvh
      start_s: 2.0
    - label: CMU 131_01 walk
      sequence: bvh:$SILENV_DATA/mocap/cmu_131_01_start_walk_stop.bvh
    - label: CMU 01_01 forward jumps
      sequence: bvh:$SILENV_DATA/mocap/cmu_01_01_forward_jumps.bvh
seeds: 1
