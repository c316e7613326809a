# learn.yaml without its margin: the same scenes, targets, starts, endpoints and splits
# (everything is seeded by `seed` and the scene ids), with flights that hold their height and
# need only miss everything by the UAV's radius. docs/experiments/closed_loop.md draws the same
# curve on it beside learn.yaml's.
extends: ../learn.yaml
name: learn_held
trajectory:
  clearance_m: 0.0  # the only difference from learn.yaml: no margin beyond the UAV's radius
