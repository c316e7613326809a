# DAgger on the default run (docs/dagger.md, docs/experiments/dagger.md, "The default run"):
# make train's reference checkpoint (runs/train-stage1) flies the default run's train split and
# fresh starts of its targets; stage 4's planner labels the states it visits; each round fine-tunes
# on the recorded flights plus every round's corrections and is flown on the 8 unseen test targets.
# Use, after make dataset and make train: python -m bench.dagger bench/configs/dagger_default.yaml
spec: ../../manifests/default.yaml
run: ../../runs/default
init: ../../runs/train-stage1
train_config: ../../train/configs/dagger.yaml
out: ../../runs/dagger-default
plot: ../../docs/dagger_default.png
rounds: 3
steps: 1000
train_seeds: 1
fresh_starts: 1
test_seeds: 3
workers: 2
