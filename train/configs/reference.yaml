# The reference recipe for the closed loop (README, "Closed loop"; `make train`): the compact model
# with its state in the target's frame, the UAV's position and heading about the target's centre
# and axes (privileged: the policy is told where the target is and which way it faces, as a
# detector with range or an operator's designation would tell a real UAV), four flow-matching
# draws per sample sharing one prefix pass, and a longer stage 1.
# Use: fgeqa train runs/default/manifest.json --stage 1 --config train/configs/reference.yaml --out runs/target-stage1
data:
  state_frame: target
train:
  flow_samples: 4
  stage1_steps: 4000
  save_every: 400
  keep_checkpoints: 10
