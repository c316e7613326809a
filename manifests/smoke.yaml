# The smoke spec: all five stages in well under a minute, for tests and a first look.
name: smoke
seed: 7
environments:
  - {name: urban_block, scenes: 1, targets_per_scene: 1}
  - {name: industrial_zone, scenes: 1, targets_per_scene: 1}
starts:
  per_target: 1
hemisphere:
  azimuth_step_deg: 45
  elevations_deg: [25, 50]
endpoints:
  max_per_target: 1
splits:
  val: 0.0
  test: 0.5
output:
  episodes_per_shard: 4
