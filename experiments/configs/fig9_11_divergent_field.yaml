# Rey Sec. 5.4, first experiment (Fig. 9-11, cost Eq. (49)): learn the reference and a
# diagonal stiffness together in the divergent force field of Eq. (50).
# Run: `dsrl learn experiments/configs/fig9_11_divergent_field.yaml` (one run) or
# `python experiments/fig9_11_divergent_field.py` (20 runs, figures, JSON summary).
#
# Units: LASA N-shape in millimetres, time in s, mass in kg, so forces are mN and
# stiffness / field gain N/m (= mN/mm).
# Mapping from the paper's unit-less workspace: 1 paper length unit = 5 mm (our N-shape
# is 65 mm across, ~13 units: the size the paper's numbers imply, e.g. the half-plane
# x1 > -5 of Sec. 5.4 covering the last part of the path).  Forces scale with lengths,
# so stiffness and field gain keep the paper's numbers (10 N/m gain, s0 = 20 N/m: a
# ratio s/gain of 2, which is what matters for the field); squared-distance weights of
# 1 per unit^2 become 1/25 per mm^2; the acceleration weight 1e-4 per (unit/s) becomes
# 2e-5 per (mm/s); the stiffness weight 5e-4 and R = 1e-6 are unchanged.
name: fig9_11_divergent_field
units: mm
seed: 0
n_updates: 100                         # Rey Sec. 5.4: 100 updates x 10 rollouts
policy:
  demos: {lasa: NShape, demos: [0, 1, 2]}
  n_components: 4
  default_stiffness: [20.0, 20.0]      # s0 = [20, 20] N/m, diagonal (Rey Sec. 5.4)
scenario:
  type: point_mass
  dt: 0.01                             # s, policy / controller / plant step
  n_steps: 500                         # 5 s: the demos last 4.7 s, the reference is at the goal by 4.7 s
  # 2 mm left (-x1) of the nominal start (-43.1, -44.4) = the demos' mean start, where the
  # ridge begins ("starts a little bit off the nominal path", Fig. 9); to the right the
  # GMR reference leaves the demos' basin and never reaches the goal
  starts: [[-45.1, -44.4]]
  point_mass:
    mass: 0.1                          # kg: s0 = 20 N/m gives omega = 14 rad/s, fast against the 0.2 Hz motion
    damping: 0.1                       # N s/m, "some damping" (lag c v / s < 0.5 mm)
    s_min: 1.0                         # N/m: the applied stiffness stays positive (sqrt(s m) real)
    s_max: 500.0                       # N/m: below the semi-implicit Euler stability limit (680 N/m)
    field:
      gain: 10.0                       # N/m = 10 mN per mm off the ridge, Rey Eq. (50)
      # ridge (nominal path, zero force): the initial policy's reference from the nominal
      # start (-43.1, -44.4) (every 15th of its 500 steps, the last point, vertices closer than
      # 0.3 mm dropped; within 0.3 mm of the dense reference).  The plant and its reference
      # start 2 mm off it, so the reference does not follow it exactly (Fig. 9).
      path: [[-43.10, -44.40], [-41.94, -37.58], [-40.61, -30.79], [-39.18, -24.44],
             [-37.65, -18.70], [-36.01, -13.68], [-34.25, -9.43], [-32.35, -6.05],
             [-30.28, -3.74], [-28.13, -3.19], [-26.31, -5.82], [-24.80, -9.81],
             [-23.46, -14.18], [-22.28, -18.85], [-21.28, -23.77], [-20.47, -28.87],
             [-19.83, -34.07], [-18.85, -38.40], [-17.00, -40.15], [-14.99, -40.10],
             [-13.05, -38.68], [-11.21, -36.07], [-9.47, -32.41], [-7.85, -27.80],
             [-6.35, -22.41], [-4.99, -16.43], [-3.44, -10.04], [-1.87, -5.24],
             [-0.89, -2.41], [-0.29, -0.72], [0.08, 0.28], [0.32, 0.89], [0.46, 1.25]]
exploration:
  type: homogeneous                    # trajectory noise as in Rey Sec. 4.1 / App. A.1
  mu_v: 0.1
  mode: relative
  floor: 1.0
  block_scales:
    # hand-tuned (Rey Sec. 5.3): mean stiffness-noise norm 5 N/m at every Gaussian's centre
    # (1/4 of s0, 1/2 of the field gain); with 2 N/m the stiffness cost moved only 8.5 -> 8.0
    # in 100 updates (4 runs), the via-point cost's rollout spread drowning its signal
    stiffness: {mu: 5.0, mode: absolute}
pi2: {n_rollouts: 10, update: pibb}    # Rey Alg. 1 (PI^BB, range temperature, alpha annealing)
task:
  R: 1.0e-6                            # Eq. (49)
  terms:
    - {type: goal, goal: [0.0, 0.0], weight: 0.04}     # Eq. (49): 1 per unit^2 = 1/25 per mm^2
    # The two turning points of the nominal path (top of the arch, bottom of the valley),
    # on the ridge (within 0.25 mm of its polyline): the task is to hold the nominal path
    # against the field, whose force is zero there.  The initial
    # actual trajectory misses them by 11.0 and 11.2 mm (17 % of the 65 mm workspace
    # diameter; its reference by 6.9 and 10.9 mm: the field pushes it further off).
    - {type: via_points, points: [[-28.7, -3.1], [-16.1, -40.3]], weight: 0.04}
    - {type: acceleration, weight: 2.0e-5}               # Eq. (49): 1e-4 per unit/s = 2e-5 per mm/s
    - {type: stiffness, weight: 5.0e-4}                  # Eq. (49), on the applied (clamped) stiffness
