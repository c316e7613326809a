# The reference recipe for the closed loop (README, "Closed loop"; `make train`'s stage 1): the
# compact model with its state in the target's frame, the UAV's position and heading about the
# target's centre and axes (privileged: the policy is told where the target is and which way it
# faces, as a detector with range or an operator's designation would tell a real UAV), four
# flow-matching draws per sample sharing one prefix pass, and its whole 12,000-step stage-1
# schedule: 4,000 steps at the peak rate, then 4,000, 2,000 and 2,000 more of everything at half
# of it, each phase trained from the last checkpoint of the one before as `--init` trains (its own
# warm-up and cosine decay, fresh optimiser moments and EMA). Each phase's checkpoints are kept
# under OUT/phases/<k>-<name>/; OUT/ holds the last one's.
# Use: fgeqa train runs/default/manifest.json --stage 1 --config train/configs/reference.yaml --out runs/train-stage1
data:
  state_frame: target
train:
  flow_samples: 4
  save_every: 400
  keep_checkpoints: 10
phases:
  - {name: reference, steps: 4000}
  - {name: more, steps: 4000, lr: 5.0e-4, init_trains: all}
  - {name: more2, steps: 2000, lr: 5.0e-4, init_trains: all}
  - {name: more3, steps: 2000, lr: 5.0e-4, init_trains: all}
