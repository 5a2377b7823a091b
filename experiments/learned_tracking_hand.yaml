# The shipped tracking network learned:hand beside the greedy search at 50 renders per frame, on 30 random hand
# motions it was not trained on (seeds 40-69; training drew its motions from seeds 1,000,000 up) and that played no
# part in choosing its recipe (experiments/learned_tracking_variants.py chose it on seeds 10-39), 2 cameras at
# 80x60. learned:hand ships with the package; the README's recipe reproduces it (about 4.6 minutes on 2 cores):
#   silenv train --algo proposal --scene hand --cameras 2 --resolution 80x60 --steps 4000 --out runs/tracking/hand \
#     --options '{"spread": [3, 4, 1], "batch": 128, "iterations": 3, "root_steps": 500}'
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
seeds: [40, 41, 42, 43, 44, 45, 46, 47, 48, 49, 50, 51, 52, 53, 54, 55, 56, 57, 58, 59, 60, 61, 62, 63, 64, 65, 66, 67, 68, 69]
