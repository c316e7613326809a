# The embedded default dataset: every environment, every question category, offline annotators.
# `make dataset` runs it into runs/default/. Every field not given here keeps the default that
# pipeline/spec.py documents; see manifests/README.md for the whole schema.
name: default
seed: 2026
environments:
  - {name: urban_block,         scenes: 5, targets_per_scene: 1}
  - {name: industrial_zone,     scenes: 5, targets_per_scene: 1}
  - {name: construction_site,   scenes: 5, targets_per_scene: 1}
  - {name: residential,         scenes: 5, targets_per_scene: 1}
  - {name: lakeside_pier,       scenes: 5, targets_per_scene: 1}
  - {name: campsite,            scenes: 5, targets_per_scene: 1}
  - {name: beach,               scenes: 5, targets_per_scene: 1}
  - {name: snow_field,          scenes: 5, targets_per_scene: 1}
  - {name: informal_settlement, scenes: 5, targets_per_scene: 1}
starts:
  per_target: 1
  yaw_offsets_deg: [0, 20, -20]
endpoints:
  max_per_target: 2
perturbation:
  share: 0.30
splits:
  val: 0.1
  test: 0.2
output:
  episodes_per_shard: 64
# Generic VQA mixed into the language stage. The shipped fixture is a small file in the
# LLaVA-Instruct-150K layout; point these at the real JSON and a COCO image folder to use it.
generic_vqa:
  json: ../annotators/fixtures/llava_mini/llava_instruct_mini.json
  images: ../annotators/fixtures/llava_mini/images
# Text Recognition is checked in the pixels: a reader (RapidOCR) must read the answer in the
# terminal view, must not read it in the initial view, and answers for the evaluation.
annotators:
  qa_verification: {backend: ocr}
  counterfactual: {backend: ocr}
  answerer: {backend: ocr}
