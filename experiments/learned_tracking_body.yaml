# The shipped body network, learned:body (a pose network that anchors the search: silenv.learning.anchor), beside
# the greedy search at 60 renders per frame (the fewest the greedy search takes for the body's 28 DOFs is 56), on
# 30 random body motions it was not trained on (seeds 10-39), 3 cameras at 80x60. The network is retrained by
#   silenv train --algo pose --scene body --cameras 3 --out silenv/learning/networks/body --overwrite
# (about 4 minutes on 2 cores); the table (about a minute):
#   silenv compare experiments/learned_tracking_body.yaml --out runs/learned_tracking_body
name: The body's pose network vs the greedy search, 60 renders per frame
base:
  scene: body
  cameras: 3
  resolution: 80x60
  sequence: random
  frames: 60
  renders_per_frame: 60
grid:
  method:
    - {label: "learned:body (then greedy chains)", optimizer: "learned:body"}
    - {label: "learned:body (then greedy default)", optimizer: "learned:body@hierarchical-greedy"}
    - {label: "learned:body (then greedy spend)", optimizer: "learned:body@hierarchical-greedy/spend"}
    - {label: "greedy (default)", optimizer: hierarchical-greedy}
    - {label: "greedy (chains)", optimizer: hierarchical-greedy, preset: chains}
    - {label: "greedy (spend)", optimizer: hierarchical-greedy, preset: spend}
seeds: [10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36,
        37, 38, 39]
