# The shipped tracking network learned:hand beside the greedy search at 50 renders per frame, on random hand
# motions it was not trained on (seeds 0-4; training drew its motions from seeds 1,000,000 up), 2 cameras at
# 80x60. learned:hand ships with the package; the README's recipe reproduces it (about 2 minutes on 2 cores):
#   silenv train --algo proposal --scene hand --cameras 2 --resolution 80x60 --steps 3000 --out runs/tracking/hand \
#     --options '{"spread": [3, 4, 1], "iterations": 3}'
#   silenv compare experiments/learned_tracking_hand.yaml --out runs/learned_tracking_hand
name: The tracking network vs the greedy search, hand, 50 renders per frame
base:
  scene: hand
  cameras: 2
  resolution: 80x60
  sequence: random
  frames: 60
  renders_per_frame: 50
grid:
  method:
    - {label: "learned:hand (then greedy spend)", optimizer: "learned:hand"}
    - {label: "greedy (default)", optimizer: hierarchical-greedy}
    - {label: "greedy (spend)", optimizer: hierarchical-greedy, preset: spend}
seeds: 5
