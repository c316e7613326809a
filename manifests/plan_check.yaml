# The plan's check: a small spec with the shape of paper_scale.yaml (five yaw offsets a start, up to
# two endpoints a target) but one start a target and two scenes an environment, seeded apart from
# the run the costs were measured on. `python -m bench pipeline` plans it, runs it, and compares.
name: plan_check
seed: 4177
environments:
  - {name: urban_block,         scenes: 2}
  - {name: industrial_zone,     scenes: 2}
  - {name: construction_site,   scenes: 2}
  - {name: residential,         scenes: 2}
  - {name: lakeside_pier,       scenes: 2}
  - {name: campsite,            scenes: 2}
  - {name: beach,               scenes: 2}
  - {name: snow_field,          scenes: 2}
  - {name: informal_settlement, scenes: 2}
starts:
  per_target: 1
endpoints:
  max_per_target: 2
splits:
  val: 0.1
  test: 0.2
