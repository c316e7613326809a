# A DAgger round's fine-tuning (bench/dagger.py, docs/dagger.md): the learning curve's recipe
# continued from the round's policy on the recorded flights plus every round's expert corrections,
# the whole model trained (the corrections are about what the camera shows), at half the peak rate.
# Use: fgeqa train RUN/manifest.json --stage 1 --config train/configs/dagger.yaml --init CKPT --out OUT
extends: learning_curve.yaml
train:
  init_trains: all
  lr: 5.0e-4
  stage1_steps: 1000
  save_every: 200
