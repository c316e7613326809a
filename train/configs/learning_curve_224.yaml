# The learning curve's recipe (learning_curve.yaml) at the dataset's own 224 x 224 in 28 px patches
# (evidence_224.yaml): the input-resolution row of the unseen-target ablation (docs/experiments/closed_loop.md,
# "Unseen targets: the learning curve"), at the curve's largest size.
# Use: fgeqa train runs/learn/manifest.json --stage 1 --config train/configs/learning_curve_224.yaml --out runs/curve/share-1-224
extends: learning_curve.yaml
model:
  image_size: 224
  patch_size: 28
