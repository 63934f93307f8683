# Rey Sec. 5.4, first experiment (Fig. 9-11): learn the reference and a diagonal
# stiffness in a divergent force field.  LASA N-shape, millimetres; forces in mN,
# stiffness in N/m (= mN/mm), mass in kg.  The paper's numbers (gain 10, s0 = [20, 20])
# are used as they are: with m = 0.1 kg the point mass tracks the reference closely
# and the field (10 mN per mm off the ridge) halves the effective stiffness at s0.
name: fig9_11_divergent_field
units: mm
seed: 0
n_updates: 100
policy:
  demos: {lasa: NShape, demos: [0, 1, 2]}
  n_components: 4
  default_stiffness: [20.0, 20.0]     # s0 = [20, 20] (diagonal stiffness)
scenario:
  type: point_mass
  dt: 0.01
  n_steps: 600
  # "starts a little bit off the nominal zero-force path": 2 mm to the right of the demo start
  starts: [[-41.1, -44.4]]
  point_mass:
    mass: 0.1
    damping: 0.1
    s_min: 1.0
    s_max: 500.0
    field: {path: initial_reference, gain: 10.0}   # ridge = the initial reference (Eq. (50))
exploration:
  type: homogeneous
  mu_v: 0.1
  mode: relative
  floor: 1.0
  block_scales:
    stiffness: {mu: 2.0, mode: absolute}   # hand-tuned: mean stiffness-noise norm 2 N/m
pi2: {n_rollouts: 10, update: pibb}
task:
  R: 1.0e-6                              # Eq. (49)
  terms:
    - {type: goal, goal: [0.0, 0.0]}
    - {type: via_points, points: [[-36.0, 8.0], [-10.0, -50.0]]}
    - {type: acceleration, weight: 1.0e-4}
    - {type: stiffness, weight: 5.0e-4}
