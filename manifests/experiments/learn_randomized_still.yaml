# learn_randomized.yaml in still air: the same scenes, targets, starts, splits, light, weather and
# camera draws (but where a windy episode had to draw its camera again), flown without wind. Its
# recorded states are the planned poses rather than poses pushed by gusts
# (docs/experiments/robustness.md, "Still air in the training data").
extends: learn_randomized.yaml
name: learn_randomized_still
uav:
  wind:
    speed_mps: [0.0, 0.0]
