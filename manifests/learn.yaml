# The learning-curve dataset: many targets, few episodes each. What a policy must learn is to fly
# to the evidence of a target it has never seen, so the curve grows the number of training
# targets (bench/learning_curve.py trains on 25%, 50% and 100% of them) and evaluates on the
# same unseen test targets. One start a target on the line of sight (no yaw offset), up to two
# endpoints: about two episodes a target. Its flights hold their height through the middle
# and come down inside the target's clear zone, so what a policy imitates passes above the
# obstacles round it, and they keep a metre's margin from everything until the last 2 m, so a
# policy that drifts off them has room. `fgeqa plan manifests/learn.yaml` gives its cost.
name: learn
seed: 4242
environments:
  - {name: urban_block,         scenes: 40, targets_per_scene: 1}
  - {name: industrial_zone,     scenes: 40, targets_per_scene: 1}
  - {name: construction_site,   scenes: 40, targets_per_scene: 1}
  - {name: residential,         scenes: 40, targets_per_scene: 1}
  - {name: lakeside_pier,       scenes: 40, targets_per_scene: 1}
  - {name: campsite,            scenes: 40, targets_per_scene: 1}
  - {name: beach,               scenes: 40, targets_per_scene: 1}
  - {name: snow_field,          scenes: 40, targets_per_scene: 1}
  - {name: informal_settlement, scenes: 40, targets_per_scene: 1}
starts:
  per_target: 1
  yaw_offsets_deg: [0]
endpoints:
  max_per_target: 2
trajectory:
  altitude: held     # keep the height until inside the target's clear zone (manifests/README.md)
  clearance_m: 1.0   # and a metre from everything beyond the UAV's radius, until the last 2 m
perturbation:
  share: 0.30
splits:
  val: 0.05
  test: 0.15
output:
  episodes_per_shard: 64
generic_vqa:
  json: ../annotators/fixtures/llava_mini/llava_instruct_mini.json
  images: ../annotators/fixtures/llava_mini/images
annotators:
  qa_verification: {backend: ocr}
  counterfactual: {backend: ocr}
  answerer: {backend: ocr}
