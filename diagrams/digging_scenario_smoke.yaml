# Smoke variant of diagrams/digging_scenario.yaml for tests: 10 pebbles (the
# shipped pebbles, 2-3 per plane), a 1 s episode, the same plant, controller, poses,
# teacher and cost. Beds for it are settled by the tests themselves (settle_bed,
# < 1 s), so "beds" is empty.
plant:
  time_step: 0.005
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: sap
  directives: diagrams/digging.dmd.yaml
gravel:
  count: 10
  radius: 0.014
  radius_spread: 0.2
  radius_seed: 0
  mass: 0.0122
  joint: planar
  planes: [-0.0525, -0.0175, 0.0175, 0.0525]
  friction: 0.6
  bed_depth: 0.058
  bulk_density: 396.0
  settle_time: 1.0
  sleep: true
  sleep_interval: 10
episode:
  duration: 1.0
  start: [0.50, 0.17, 0.0]
  goal: [0.78, 0.20, 0.45]
  payload_window: 0.1
policy:
  n_components: 4
  default_stiffness: 150.0
  em_seed: 1
beds: []
name: digging_smoke
