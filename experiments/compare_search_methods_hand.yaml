# Issue 18's search families on the hand: the real Leap Motion grab (2 cameras, 10 Hz, 30 frames, 2 steps per
# DOF off the true first pose) and smooth random motion (3 cameras, 60 frames, from the true pose), seeds 0-2.
#   silenv compare experiments/compare_search_methods_hand.yaml --out runs/compare_search_methods_hand
name: Search methods on the hand
base:
  scene: hand
  resolution: 80x60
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
    - label: annealed PF partitioned by fingers, 2000
      optimizer: annealed-pf
      preset: partitioned
      renders_per_frame: 2000
    - label: staged search by fingers, 2000
      optimizer: staged-search
      renders_per_frame: 2000
  motion:
    - label: Leap grab, 2 cameras
      cameras: 2
      sequence: leap:$SILENV_DATA/hand/leap_grab.json
      fps: 10
      frames: 30
      init_noise: 2.0
    - label: random, 3 cameras
      cameras: 3
      sequence: random
      frames: 60
seeds: 3
