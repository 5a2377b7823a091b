# A policy trained with silenv train beside the search methods, at equal render budget, on random hand
# motions it was not trained on (seeds 0-4; training drew its motions from other seeds). The policy is the
# README's recipe, behaviour cloning of the true correction then PPO (about 5 minutes on 2 cores):
#   silenv train --algo ppo --scene hand --steps 20000 --clone-pairs 40000 --out runs/rl_clone_hand \
#     --eval-episodes 5 --options '{"learning_rate": 0.00003}' \
#     --env '{"cameras": 1, "resolution": "40x30", "frames": 20, "renders_per_frame": 50, "sequence": "random", "new_motion": true}'
#   silenv compare experiments/rl_vs_greedy.yaml --out runs/rl_vs_greedy
name: A trained policy vs the search methods, 50 renders per frame
base:
  scene: hand
  cameras: 1
  resolution: 40x30
  sequence: random
  frames: 20
  renders_per_frame: 50
  error: normalized
grid:
  optimizer:
    - sb3:../runs/rl_clone_hand
    - hierarchical-greedy
    - coordinate-descent
    - random-search
seeds: 5
