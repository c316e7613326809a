# DAgger on the default run (docs/dagger.md, docs/experiments/dagger.md, "The default run"):
# dagger_learn.yaml's loop from make train's reference checkpoint (runs/train-stage1), flown on
# the default run's train split and fresh starts of its targets, tested on its 8 unseen targets.
# Use, after make dataset and make train: python -m bench.dagger bench/configs/dagger_default.yaml
extends: dagger_learn.yaml
spec: ../../manifests/default.yaml
run: ../../runs/default
init: ../../runs/train-stage1
out: ../../runs/dagger-default
plot: ../../docs/dagger_default.png
