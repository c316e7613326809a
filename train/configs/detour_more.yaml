# target_more.yaml with the detours drawn three times as often: the samples of every recorded
# flight that is not the direct path (an arc over, the long way round, the lift path; a quarter of
# learn.yaml's training frames) come three times an epoch. The route choices that still collide
# on unseen targets are these flights' (README, "The shape of the recorded flights").
# Use: fgeqa train runs/learn/manifest.json --stage 1 --config train/configs/detour_more.yaml \
#        --init runs/curve/share-1-more --out runs/curve/share-1-detour --steps 2000
extends: target_more.yaml
data:
  detour_repeat: 3
