# learn.yaml with the lift path tried first: the same scenes, targets, starts, endpoints and
# splits; a flight rises 6 m above its higher end, crosses and comes straight down onto the
# endpoint wherever that path keeps the margin, and orbits only where it does not. It has about
# 2.7 times learn.yaml's frames, so `fgeqa plan` puts it past the hour on 2 cores. The study
# (docs/experiments/closed_loop.md) measures it at the largest size.
extends: ../learn.yaml
name: learn_lift
trajectory:
  first: lift6  # the only difference from learn.yaml: up, across and down, tried first
