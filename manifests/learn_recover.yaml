# learn.yaml with twice the recovery samples: the same scenes, targets, starts, endpoints and
# splits; 60% of the flights instead of 30% are pushed off their path part of the way and
# recorded flying back onto it. Trained without any recovery samples the curve's largest model
# hit its own target 2.5 times as often; this measures the other direction. The README's curve
# section ("The shape of the recorded flights") trains and flies it at the largest size.
name: learn_recover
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
  share: 0.60      # twice learn.yaml's (the paper's) 30%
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
