# learn.yaml with twice the recovery samples: the same scenes, targets, starts, endpoints and
# splits; 60% of the flights instead of 30% are pushed off their path part of the way and
# recorded flying back onto it. Trained without any recovery samples the curve's largest model
# hit its own target 2.5 times as often; this measures the other direction. The study
# (docs/experiments/closed_loop.md, "The shape of the recorded flights") trains and flies it at the largest size.
extends: ../learn.yaml
name: learn_recover
perturbation:
  share: 0.60  # twice learn.yaml's (the paper's) 30%
