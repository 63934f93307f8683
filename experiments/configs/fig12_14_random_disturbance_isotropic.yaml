# Rey Sec. 5.4, second experiment (Fig. 12-14, cost Eq. (51)): the same via-points, a
# constant force in a half-plane that is present in half of the trials; every rollout is
# evaluated with and without it and the two costs are averaged (situation_reduce: mean).
# ISOTROPIC stiffness (one output applied to both axes, Rey App. C.1), the twin of
# fig12_14_random_disturbance.yaml (diagonal) for Fig. 14b; only the stiffness lines differ.
# Run: `dsrl learn experiments/configs/fig12_14_random_disturbance.yaml` (one run) or
# `python experiments/fig12_14_random_disturbance.py` (20 runs of both, figures, JSON).
#
# Units and the mapping from the paper's unit-less workspace as in
# fig9_11_divergent_field.yaml: mm, s, kg, mN, N/m; 1 paper length unit = 5 mm, forces
# scale with lengths, so stiffness keeps the paper's numbers.  The paper's disturbance
# f = [0, 10] for x1 > -5:
#  - force [0, 10] units -> [0, 50] mN: at s0 = 10 N/m the path shifts by f/s = 5 mm (the
#    paper's 1 unit) upwards in the half-plane, which s0 visibly cannot hold (Fig. 12):
#    the valley via-point is missed by 15.1 mm instead of 10.1 mm, the goal by 6.4 mm
#    instead of 1.4 mm;
#  - half-plane x1 > -5 units -> x1 > -25 mm, placed relative to the via-points: between
#    the arch's via-point (x1 = -28.7, outside) and the valley's (x1 = -16.1, inside), so it
#    covers the last part of the path (the descent after the arch, the valley and the
#    final rise to the goal).
# Cost weights (Eq. (51)): squared distances 1 per unit^2 = 1/25 per mm^2; acceleration
# 1e-3 per unit/s = 2e-4 per mm/s; stiffness 2e-4 and R = 1e-6 unchanged.
name: fig12_14_random_disturbance_isotropic
units: mm
seed: 0
n_updates: 100                         # Rey Sec. 5.4: 100 updates x 10 rollouts
policy:
  demos: {lasa: NShape, demos: [0, 1, 2]}
  n_components: 4
  default_stiffness: 10.0              # s0 = 10 N/m on both axes, isotropic (one stiffness output)
scenario:
  type: point_mass
  dt: 0.01                             # s
  n_steps: 500                         # 5 s: the demos last 4.7 s
  starts: [[-45.1, -44.4]]             # the start of the first experiment (same initial policy and task)
  point_mass:
    mass: 0.1                          # kg (as in the first experiment)
    damping: 0.1                       # N s/m
    s_min: 1.0                         # N/m
    s_max: 500.0                       # N/m
    half_plane: {force: [0.0, 50.0], normal: [1.0, 0.0], offset: -25.0}   # f = [0, 50] mN where x1 > -25 mm
  situations:                          # every rollout sees both (Rey Sec. 5.4)
    - {name: disturbed, half_plane_scale: 1.0}
    - {name: undisturbed, half_plane_scale: 0.0}
exploration:
  type: homogeneous
  mu_v: 0.1
  mode: relative
  floor: 1.0
  block_scales:
    # the same per-axis exploration as the diagonal twin: its 2-D noise of mean norm 5 N/m
    # has per-axis std 5 / sqrt(pi/2) = 3.99 N/m; a 1-D noise with that std has mean |eps|
    # 3.99 sqrt(2/pi) = 3.18 N/m
    stiffness: {mu: 3.1831, mode: absolute}
pi2: {n_rollouts: 10, update: pibb}
task:
  R: 1.0e-6                            # Eq. (51)
  situation_reduce: mean               # the cost of a rollout is the mean over the two trials
  terms:
    - {type: goal, goal: [0.0, 0.0], weight: 0.04}       # Eq. (51): 1 per unit^2 = 1/25 per mm^2
    # the via-points of the first experiment (the nominal path's turning points); the initial
    # actual trajectory misses them by 7.0 and 10.1 mm undisturbed, 7.0 and 15.1 mm disturbed
    # (>= 10 % of the 65 mm workspace diameter)
    - {type: via_points, points: [[-28.7, -3.1], [-16.1, -40.3]], weight: 0.04}
    - {type: acceleration, weight: 2.0e-4}               # Eq. (51): 1e-3 per unit/s = 2e-4 per mm/s
    # Eq. (51) on the stiffness applied to BOTH axes, as for the diagonal twin:
    # 2e-4 ||[s, s]|| (dims: 2 expands the isotropic stiffness before the norm)
    - {type: stiffness, weight: 2.0e-4, dims: 2}
