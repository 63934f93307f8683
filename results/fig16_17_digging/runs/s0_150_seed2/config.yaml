name: digging_s0_150_seed2
units: m
seed: 2
n_updates: 10
backend: drake
parallel: pool
workers: null
policy:
  demos:
    file: data/digging/demos.npz
  n_components: 4
  n_in: 2
  extra_names:
  - omega
  fit_seed: 1
  default_stiffness: 150.0
task: {}
scenario:
  type: digging
  digging:
    plant:
      time_step: 0.005
      contact_model: hydroelastic_with_fallback
      discrete_contact_approximation: sap
      directives: diagrams/digging.dmd.yaml
    gravel:
      count: 120
      radius: 0.014
      radius_spread: 0.2
      radius_seed: 0
      mass: 0.0122
      joint: planar
      planes:
      - -0.0525
      - -0.0175
      - 0.0175
      - 0.0525
      friction: 0.6
      resolution_factor: 0.5
      dissipation: 20.0
      relaxation_time: 0.01
      point_stiffness: 100000.0
      spawn_gap: 0.004
      spawn_jitter: 0.003
      settle_time: 3.0
      settle_speed: 0.005
      sleep: true
      sleep_distance: 0.08
      sleep_speed: 0.01
      sleep_interval: 10
      bed_depth: 0.058
      bulk_density: 396.0
    controller:
      damping_ratio: 1.0
      orientation_scale: 10.0
      k_out_translation: 2000.0
      k_out_rotation: 50.0
      k_null: 10.0
      d_null: 2.0
      s_min: 10.0
      s_max: 3000.0
      damping_mode: double_diagonalization
      cap_at_time_step: true
    episode:
      duration: 15.0
      start:
      - 0.5
      - 0.17
      - 0.0
      goal:
      - 0.78
      - 0.2
      - 0.45
      target_payload: null
      payload_window: 0.1
      w_gravel: 1.0
      w_goal: 10.0
      w_force: 1.0e-06
      w_stiffness: 5.0e-07
      w_acceleration: 0.0001
      R: 1.0e-12
    policy:
      n_components: 4
      default_stiffness: 150.0
      em_seed: 1
    teacher:
      n_demos: 5
      seed: 0
      entry_x: 0.56
      depth: 0.065
      angle: -0.8
      drag_depth: 0.025
      drag: 0.18
      drag_angle: -0.15
      speed: 0.06
      scoop_angle: 0.45
      approach: 0.09
      variation:
        entry_x: 0.02
        depth: 0.008
        drag_depth: 0.008
        angle: 0.1
        speed: 0.01
      dt: 0.01
      n_samples: 400
    beds:
    - data/digging/beds/bed_0.npz
    - data/digging/beds/bed_1.npz
    - data/digging/beds/bed_2.npz
    - data/digging/beds/bed_3.npz
    - data/digging/beds/bed_4.npz
    - data/digging/beds/bed_5.npz
    - data/digging/beds/bed_6.npz
    - data/digging/beds/bed_7.npz
    - data/digging/beds/bed_8.npz
    - data/digging/beds/bed_9.npz
    - data/digging/beds/bed_10.npz
    - data/digging/beds/bed_11.npz
    - data/digging/beds/bed_12.npz
    - data/digging/beds/bed_13.npz
    - data/digging/beds/bed_14.npz
    - data/digging/beds/bed_15.npz
    - data/digging/beds/bed_16.npz
    - data/digging/beds/bed_17.npz
    - data/digging/beds/bed_18.npz
    - data/digging/beds/bed_19.npz
    - data/digging/beds/bed_20.npz
    - data/digging/beds/bed_21.npz
    - data/digging/beds/bed_22.npz
    - data/digging/beds/bed_23.npz
    demos: data/digging/demos.npz
    name: digging
  bed_mode: update
  beds_per_update: 1
  learn_beds:
  - 0
  - 1
  - 2
  - 3
  - 4
  - 5
  - 6
  - 7
  eval_beds:
  - 14
  - 15
  - 16
  - 17
  - 18
  - 19
  - 20
  - 21
  - 22
  - 23
exploration:
  type: homogeneous
  mode: relative
  mu_v: 0.01
  floor: 0.05
  block_scales:
    omega:
      mu: 0.01
      mode: relative
    stiffness:
      mu: 0.25
      mode: relative
pi2:
  n_rollouts: 8
  include_nominal: true
  update: pibb
  temperature: median
ray_address: null
