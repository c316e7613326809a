# learn.yaml with a look-ahead: the same scenes, targets, starts, endpoints, splits and paths;
# only the camera's yaw differs. Orbiting the target with the camera on it, the UAV flies
# sideways: in learn.yaml's test flights the way it goes is outside the camera's view in two
# steps of three. Here, through the middle of a flight, the camera turns from the target toward
# the way the UAV is going by up to 25 degrees (the target stays in view), and is back on the
# target before the arrival. The README's curve section measures it at the largest size.
name: learn_ahead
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
  look_ahead_deg: 25 # the only difference from learn.yaml: the camera leads toward the way it goes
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
