# learn.yaml without its margin: the same scenes, targets, starts, endpoints and splits
# (everything is seeded by `seed` and the scene ids), with flights that hold their height and
# need only miss everything by the UAV's radius. The README's curve section draws the same
# curve on it beside learn.yaml's.
name: learn_held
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
