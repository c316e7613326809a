# The learning-curve dataset: many targets, few episodes each. What a policy must learn is to fly
# to the evidence of a target it has never seen, so the curve grows the number of training
# targets (bench/learning_curve.py trains on 25%, 50% and 100% of them) and evaluates on the
# same unseen test targets. One start a target, the line of sight and one yaw offset, up to two
# endpoints: about three episodes a target. `fgeqa plan manifests/learn.yaml` gives its cost.
name: learn
seed: 4242
environments:
  - {name: urban_block,         scenes: 45, targets_per_scene: 1}
  - {name: industrial_zone,     scenes: 45, targets_per_scene: 1}
  - {name: construction_site,   scenes: 45, targets_per_scene: 1}
  - {name: residential,         scenes: 45, targets_per_scene: 1}
  - {name: lakeside_pier,       scenes: 45, targets_per_scene: 1}
  - {name: campsite,            scenes: 45, targets_per_scene: 1}
  - {name: beach,               scenes: 45, targets_per_scene: 1}
  - {name: snow_field,          scenes: 45, targets_per_scene: 1}
  - {name: informal_settlement, scenes: 45, targets_per_scene: 1}
starts:
  per_target: 1
  yaw_offsets_deg: [0, 20]
endpoints:
  max_per_target: 2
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
