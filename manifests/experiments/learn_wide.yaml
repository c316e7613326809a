# learn.yaml with twice the scenes: 80 of each environment instead of 40, so about twice the
# training targets, everything else as learn.yaml (seed, starts, endpoints, flights, splits). The
# first 40 scenes of each environment are learn.yaml's. It extends the learning curve past
# learn.yaml's largest size, where the unseen-target collisions left are route choices round
# obstacles the policy has not met. It builds past the hour on 2 cores (`fgeqa plan` gives its
# cost), so it is a variant, not the curve's spec. docs/experiments/closed_loop.md measures it.
extends: ../learn.yaml
name: learn_wide
environments:
  - {name: urban_block,         scenes: 80, targets_per_scene: 1}
  - {name: industrial_zone,     scenes: 80, targets_per_scene: 1}
  - {name: construction_site,   scenes: 80, targets_per_scene: 1}
  - {name: residential,         scenes: 80, targets_per_scene: 1}
  - {name: lakeside_pier,       scenes: 80, targets_per_scene: 1}
  - {name: campsite,            scenes: 80, targets_per_scene: 1}
  - {name: beach,               scenes: 80, targets_per_scene: 1}
  - {name: snow_field,          scenes: 80, targets_per_scene: 1}
  - {name: informal_settlement, scenes: 80, targets_per_scene: 1}
