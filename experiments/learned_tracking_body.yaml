# A tracking network for the body beside the greedy search at 60 renders per frame (the fewest the greedy search
# takes for the body's 28 DOFs is 56), on 10 random body motions it was not trained on (seeds 10-19), 3 cameras at
# 80x60. It does not ship (it tracks no better than the greedy search): train it first (about 7 minutes on 2 cores),
#   silenv train --algo proposal --scene body --cameras 3 --resolution 80x60 --steps 4000 --out runs/tracking/body \
#     --options '{"spread": [2.5, 3, 3, 1.5], "scales": [0.5, 3], "batch": 128, "iterations": 3}'
#   silenv compare experiments/learned_tracking_body.yaml --out runs/learned_tracking_body
# (the network's folder is named from this file's folder).
name: A tracking network vs the greedy search, body, 60 renders per frame
base:
  scene: body
  cameras: 3
  resolution: 80x60
  sequence: random
  frames: 60
  renders_per_frame: 60
grid:
  method:
    - {label: "learned:runs/tracking/body (then greedy spend)", optimizer: "learned:../runs/tracking/body"}
    - {label: "greedy (default)", optimizer: hierarchical-greedy}
    - {label: "greedy (spend)", optimizer: hierarchical-greedy, preset: spend}
seeds: [10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
