# The reference recipe (reference.yaml: the target's frame, four flow-matching draws per sample) at
# the dataset's own 224 x 224 (evidence_224.yaml: 28 px patches), on the default schedule's 1,200
# stage-1 steps: the stage-1 model under the answer head that item 5 of the closed loop measures,
# whose terminal views the head reads at the size the pixel rule calls legible (docs/experiments/closed_loop.md,
# "The answer head on its own views").
# Use: fgeqa train runs/default/manifest.json --stage 1 --config train/configs/reference_224.yaml --out runs/r224-stage1
#      fgeqa train runs/default/manifest.json --stage 2 --init runs/r224-stage1 --out runs/r224-stage2
model:
  image_size: 224
  patch_size: 28
data:
  state_frame: target
train:
  flow_samples: 4
  stage1_steps: 1200
