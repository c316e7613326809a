# learn.yaml with the lift path tried first: the same scenes, targets, starts, endpoints and
# splits; a flight rises 6 m above its higher end, crosses and comes straight down onto the
# endpoint wherever that path keeps the margin, and orbits only where it does not. It has about
# 2.7 times learn.yaml's frames, so `fgeqa plan` puts it past the hour on 2 cores. The README's
# curve section measures it at the largest size.
name: learn_lift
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
  first: lift6       # the only difference from learn.yaml: up, across and down, tried first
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
