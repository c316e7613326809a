# Training on from a stage-1 checkpoint (`--init`; its data encoding and statistics): everything
# trainable, at half the peak learning rate, 4,000 steps unless --steps says otherwise. The later
# phases of reference.yaml and learning_curve_6000.yaml are this.
# Use: fgeqa train runs/default/manifest.json --stage 1 --config train/configs/target_more.yaml \
#        --init runs/train-stage1 --out runs/train-more-stage1
train:
  init_trains: all
  lr: 5.0e-4
  flow_samples: 4
  stage1_steps: 4000
  save_every: 400
  keep_checkpoints: 10
