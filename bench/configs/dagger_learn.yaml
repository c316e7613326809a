# DAgger on manifests/learn.yaml (docs/dagger.md, docs/experiments/dagger.md): the 2,000-step
# learning-curve model (bench.learning_curve's share-1) flies the train split and fresh starts of
# its targets; stage 4's planner labels the states it visits; each round fine-tunes on the
# recorded flights plus every round's corrections and is flown on the unseen test targets.
# Use: python -m bench.dagger bench/configs/dagger_learn.yaml
spec: ../../manifests/learn.yaml
run: ../../runs/learn
init: ../../runs/curve/share-1
train_config: ../../train/configs/dagger.yaml
out: ../../runs/dagger
plot: ../../docs/dagger.png
rounds: 3
steps: 1000
train_seeds: 1
fresh_starts: 1
test_seeds: 3
workers: 2
