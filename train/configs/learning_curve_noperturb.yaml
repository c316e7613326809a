# The learning curve's recipe (learning_curve.yaml) without the perturbed (recovery) episodes among
# its action samples: the recovery-share row of the unseen-target ablation (docs/experiments/closed_loop.md,
# "Unseen targets: the learning curve"), at the curve's largest size.
# Use: fgeqa train runs/learn/manifest.json --stage 1 --config train/configs/learning_curve_noperturb.yaml --out runs/curve/share-1-noperturb
extends: learning_curve.yaml
data:
  perturbed: false
