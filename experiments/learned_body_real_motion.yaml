# The shipped body network, learned:body, beside the greedy search on real motion it was not trained on: four
# captures of the shared data (CMU 131_01 walk, 13_26 wave, 01_01 jumps; boxing), 3 s at 30 frames per second from
# the true first pose, 60 renders per frame, 3 cameras at 80x60. The network learned random motions only: this is
# where it must not do harm.
#   silenv compare experiments/learned_body_real_motion.yaml --out runs/learned_body_real_motion
# About 20 s on 2 cores. $SILENV_DATA defaults to the shared data folder beside the repository.
name: The body's pose network vs the greedy search on real motion, 60 renders per frame
base:
  scene: body
  cameras: 3
  resolution: 80x60
  fps: 30
  frames: 90
  renders_per_frame: 60
grid:
  method:
    - {label: "learned:body", optimizer: "learned:body"}
    - {label: "learned:body (then greedy default)", optimizer: "learned:body@hierarchical-greedy"}
    - {label: "greedy (default)", optimizer: hierarchical-greedy}
    - {label: "greedy (chains)", optimizer: hierarchical-greedy, preset: chains}
  motion:
    - {label: CMU 131_01 walk, sequence: "bvh:$SILENV_DATA/mocap/cmu_131_01_start_walk_stop.bvh", start_s: 2.0}
    - {label: CMU 13_26 wave, sequence: "bvh:$SILENV_DATA/mocap/cmu_13_26_direct_traffic_wave.bvh", start_s: 2.0}
    - {label: CMU 01_01 jumps, sequence: "bvh:$SILENV_DATA/mocap/cmu_01_01_forward_jumps.bvh", start_s: 1.0}
    - {label: boxing, sequence: "bvh:$SILENV_DATA/mocap/boxing_toes.bvh", start_s: 1.0}
seeds: [0]
