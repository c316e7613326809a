# The learning curve's 6,000-step recipe at its largest size (README, "Against the goal"; "The shape
# of the recorded flights"): learning_curve.yaml's 2,000 steps, then 2,000 more of everything at
# half the peak rate, then 2,000 more that also draw the detours three times as often (the samples
# of every recorded flight that is not the direct path: an arc over, the long way round, the lift
# path; a quarter of learn.yaml's training frames, and the route choices that still collide on
# unseen targets). Each phase trains from the last checkpoint of the one before as `--init` does;
# OUT/phases/2-more/ is the 4,000-step checkpoint.
# Use: fgeqa train runs/learn/manifest.json --stage 1 --config train/configs/detour_more.yaml --out runs/curve/share-1-detour
extends: learning_curve.yaml
phases:
  - {name: curve, steps: 2000}
  - {name: more, steps: 2000, lr: 5.0e-4, init_trains: all}
  - {name: detour, steps: 2000, lr: 5.0e-4, init_trains: all, detour_repeat: 3}
