# Training on: 4,000 more stage-1 steps of everything from a train/configs/reference.yaml checkpoint
# (its data config and statistics), at half the peak learning rate.
# Use: fgeqa train runs/default/manifest.json --stage 1 --config train/configs/target_more.yaml \
#        --init runs/target-stage1 --out runs/target2-stage1
train:
  init_trains: all
  lr: 5.0e-4
  flow_samples: 4
  stage1_steps: 4000
  save_every: 400
  keep_checkpoints: 10
