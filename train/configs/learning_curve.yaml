# The learning curve's recipe (bench/learning_curve.py; README, "The learning curve"): the reference
# recipe (reference.yaml: the target's frame, four flow-matching draws per sample), one phase of
# 2,000 steps (half its first), so that three sizes train in one sitting on 2 cores (about 20 min each).
# Use: python -m bench.learning_curve --run runs/learn --out runs/curve --config train/configs/learning_curve.yaml --sampled
data:
  state_frame: target
train:
  flow_samples: 4
  stage1_steps: 2000
  save_every: 400
  keep_checkpoints: 10
