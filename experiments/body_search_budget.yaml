# The body's random motion by renders per frame: the greedy search (paper, spend) against the staged search,
# 3 cameras, 80x60, 60 frames, starting at the true first pose, five held-back motions (seeds 10-14), one run at
# a time. Where more renders take each method (README, "What makes the body harder"). About 3 minutes on the
# 2-core machine:
#   silenv compare experiments/body_search_budget.yaml --workers 1 --out runs/body_search_budget
name: Body random motion, search by budget
base:
  scene: body
  sequence: random
  cameras: 3
  resolution: 80x60
  frames: 60
grid:
  method:
    - {label: greedy (paper), optimizer: hierarchical-greedy, preset: paper}
    - {label: greedy (spend), optimizer: hierarchical-greedy, preset: spend}
    - {label: staged search, optimizer: staged-search}
  renders_per_frame: [60, 150, 600, 1600]
seeds: [10, 11, 12, 13, 14]
