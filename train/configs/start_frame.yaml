# The previous reference recipe (docs/experiments/closed_loop.md, the `ref` rows of the ablation): the compact
# model with its state in the frame of the episode's start pose (so a flight looks the same
# wherever its scene lies and whichever way its start faces), four flow-matching draws per sample
# sharing one prefix pass, and a longer stage 1.
# Use: fgeqa train runs/default/manifest.json --stage 1 --config train/configs/start_frame.yaml --out runs/ref-stage1
data:
  state_frame: start
train:
  flow_samples: 4
  stage1_steps: 4000
  save_every: 400
  keep_checkpoints: 10
