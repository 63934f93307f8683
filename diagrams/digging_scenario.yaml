# The digging scenario of Rey Sec. 6 (dsrl_drake.scenarios.digging.DiggingConfig,
# loaded by load_digging_config; unknown keys are errors). SI units. Scene:
# diagrams/digging.dmd.yaml (iiwa 14 + shovel on the F/T weld + gravel box) and the
# pebbles below. "plant" holds fields of Drake's MultibodyPlantConfig (+ directives).
# Relative paths resolve against this file's folder first, then the package resources.
# Why these numbers: docs/digging_design.md and experiments/make_digging_data.py.
plant:
  time_step: 0.005              # plant = controller = policy = integrator period (s)
  contact_model: hydroelastic_with_fallback   # shovel (compliant) - pebble (rigid): hydroelastic
  discrete_contact_approximation: sap         # pebble-pebble / pebble-box: point contact
  directives: diagrams/digging.dmd.yaml
gravel:
  count: 120                    # pebbles (30 per plane)
  radius: 0.014                 # mean radius (m); radii 0.0112 - 0.0168 (spread 20 %)
  radius_spread: 0.2
  radius_seed: 0
  mass: 0.0122                  # kg at the mean radius (1060 kg/m^3, lightweight aggregate); ~ r^3
  joint: planar                 # one PlanarJoint each in an x-z plane (3 DOF)
  planes: [-0.0525, -0.0175, 0.0175, 0.0525]   # world y: 4 slabs of 3.5 cm = the blade width
  friction: 0.6                 # pebble Coulomb friction (shovel and box: 0.6)
  resolution_factor: 0.5        # rigid-hydroelastic mesh resolution hint = 0.5 r
  dissipation: 20.0             # Hunt-Crossley (s/m)
  relaxation_time: 0.01         # SAP (s)
  point_stiffness: 100000.0     # point-contact fallback (N/m)
  spawn_gap: 0.004
  spawn_jitter: 0.003
  settle_time: 3.0
  settle_speed: 0.005
  sleep: true                   # lock pebbles at rest > sleep_distance from the shovel
  sleep_distance: 0.08
  sleep_speed: 0.01
  sleep_interval: 10
  bed_depth: 0.058              # measured mean surface height of the shipped beds (m)
  bulk_density: 396.0           # measured: pebble mass / bed volume (kg/m^3) -> W_target 3.48 N
controller:
  damping_ratio: 1.0
  orientation_scale: 10.0       # pitch stiffness = 10 s (Rey Sec. 6)
  k_out_translation: 2000.0
  k_out_rotation: 50.0
  k_null: 10.0
  d_null: 2.0
  s_min: 10.0                   # stiffness bounds (N/m)
  s_max: 3000.0
  damping_mode: double_diagonalization
  cap_at_time_step: true        # modal frequencies <= 0.4 / dt (the 10 s pitch mode)
episode:
  duration: 15.0                # Rey Sec. 6: 15 s
  start: [0.50, 0.17, 0.0]      # tool [x1, x2, phi] at rest at the start (above the bed)
  goal: [0.78, 0.20, 0.45]      # end of the scoop, lifted out of the gravel
  target_payload: null          # null: level fill of the blade = 8.96e-4 m^3 * bulk_density * g
  payload_window: 0.1
  w_gravel: 1.0                 # Rey Eq. (35): (W_target - W)
  w_goal: 10.0
  w_force: 1.0e-06
  w_stiffness: 5.0e-07
  w_acceleration: 0.0001
  R: 1.0e-12
policy:
  n_components: 4
  default_stiffness: 150.0      # s0 of the initial policy (N/m): the first run of Rey Sec. 6
  em_seed: 1
teacher:                        # scripted teacher: base scoop + stated variation
  n_demos: 5
  seed: 0
  entry_x: 0.56                 # tool x1 at the bottom of the slice-in (m)
  depth: 0.065                  # tool height there: the blade tip at the box floor (m)
  angle: -0.80                  # attack pitch: slice in along the blade axis (rad)
  drag_depth: 0.025             # tool height at the end of the drag: blade on the floor (m)
  drag: 0.18                    # drag length (m)
  drag_angle: -0.15
  speed: 0.06
  scoop_angle: 0.45
  approach: 0.09
  variation: {entry_x: 0.02, depth: 0.008, drag_depth: 0.008, angle: 0.10, speed: 0.01}
  dt: 0.01
  n_samples: 400
beds:
- data/digging/beds/bed_0.npz
- data/digging/beds/bed_1.npz
- data/digging/beds/bed_2.npz
- data/digging/beds/bed_3.npz
- data/digging/beds/bed_4.npz
demos: data/digging/demos.npz
name: digging
