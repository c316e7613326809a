# The learning curve's 6,000-step recipe at its largest size (docs/experiments/closed_loop.md,
# "Against the goal"), its whole stage-1 schedule in one file: learning_curve.yaml's 2,000 steps;
# 2,000 more of everything at half the peak rate (target_more.yaml); 2,000 more that also draw the
# detours three times as often (detour_more.yaml). Each phase trains from the last checkpoint of
# the one before as `--init` does, so one call gives the bytes of those three calls; the
# 4,000-step checkpoint is OUT/phases/2-more/.
# Use: fgeqa train runs/learn/manifest.json --stage 1 --config train/configs/learning_curve_6000.yaml --out runs/curve/share-1-detour
extends: learning_curve.yaml
phases:
  - {name: curve, steps: 2000}
  - {name: more, steps: 2000, lr: 5.0e-4, init_trains: all}
  - {name: detour, steps: 2000, lr: 5.0e-4, init_trains: all, detour_repeat: 3}
