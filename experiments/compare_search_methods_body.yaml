# Issue 18's search families on real body motion: three CMU captures, 3 cameras, 80x60, 10 Hz, 30 frames,
# each run starting 2 steps per DOF off the true first pose (the README's Results settings), seeds 0-2.
#   silenv compare experiments/compare_search_methods_body.yaml --out runs/compare_search_methods_body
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
    - label: greedy (paper), 150
      optimizer: hierarchical-greedy
      preset: paper
      renders_per_frame: 150
    - label: greedy (spend preset), 1000
      optimizer: hierarchical-greedy
      preset: spend
      renders_per_frame: 1000
    - label: PSO (FORTH) 64x25
      optimizer: pso
      preset: forth
      renders_per_frame: 1600
    - label: PSO (FORTH, by levels) 64x25
      optimizer: pso
      preset: forth-hierarchical
      renders_per_frame: 1600
    - label: annealed PF, 4000
      optimizer: annealed-pf
      renders_per_frame: 4000
    - label: annealed PF partitioned by limbs, 4000
      optimizer: annealed-pf
      preset: partitioned
      renders_per_frame: 4000
    - label: staged search by limbs, 4000
      optimizer: staged-search
      renders_per_frame: 4000
    - label: staged search by limbs, 3000
      optimizer: staged-search
      renders_per_frame: 3000
  motion:
    - label: CMU 13_26 wave, from 2 s
      sequence: bvh:$SILENV_DATA/mocap/cmu_13_26_direct_traffic_wave.bvh
      start_s: 2.0
    - label: CMU 131_01 walk
      sequence: bvh:$SILENV_DATA/mocap/cmu_131_01_start_walk_stop.bvh
    - label: CMU 01_01 forward jumps
      sequence: bvh:$SILENV_DATA/mocap/cmu_01_01_forward_jumps.bvh
seeds: 3
