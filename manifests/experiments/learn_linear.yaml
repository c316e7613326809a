# The learning-curve dataset of learn_held.yaml with the default, linear altitude: the same scenes,
# targets, starts, endpoints and splits (everything is seeded by `seed` and the scene ids), only
# the flights' height changes evenly along the way instead of being held. The study
# (docs/experiments/closed_loop.md) trains on both to measure what the held altitude does.
extends: learn_held.yaml
name: learn_linear
trajectory:
  altitude: linear  # the only difference from learn_held.yaml
