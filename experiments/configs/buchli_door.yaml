# Buchli Sec. 5.2.2 (Figs 11-12) on the iiwa (models/iiwa14_primitive.sdf; Buchli's CBi
# left arm, 7 DOF): push open a hinged door (models/door.sdf) whose hinge has a
# regularized-Coulomb static friction (dsrl_drake.systems.fixtures.HingeFriction; the
# torque law is dsrl_drake.plants.fixtures.regularized_coulomb).
# PI² learns the 7 DMP references and the 7 gain schedules together.
# Run: python experiments/buchli_door.py [--runs R --updates U]
# Units: rad, s, Nm, Nm/rad.
name: buchli_door
n_updates: 100
snapshots: [0, 6, 100]               # Buchli Fig. 12: 0/6/100 updates
robot: {robot: iiwa, gravity_compensation: true}
door:
  # hinge axis vertical at 0.35 m from the base axis, azimuth 0.1 rad; the 0.5 m panel
  # extends radially outwards; the flange (sweeping towards -y with joint 1) meets it
  # ~0.23 m from the hinge at t ~ 0.6 s.
  azimuth: 0.1
  radius: 0.35
  height: 0.0
  # breakaway torque: constant gains 20 (all joints) leave the door at psi_N = 0.045 rad
  # (creep of the regularized friction), (joint 1 100, rest 60): 0.21, (200, 100): 0.52
  # (probe sweep; tau_s 25 Nm would leave even (200, 100) at 0.11).
  tau_s: 15.0
  omega_s: 0.01
dmp:
  q0: [0.5, 0.6, 0.0, -1.4, 0.0, 1.0, 0.0]    # flange (0.54, 0.29, 0.42) m
  goal: [-0.4, 0.7, 0.1, -1.3, 0.1, 1.1, 0.1]  # every joint moves (DMP shaping needs g != q0)
  duration: 1.0                      # 500 steps at 500 Hz
  dt: 0.002
  n_basis: 10
  # "one tenth of the default gains": 20 Nm/rad = 1/10 of a nominal 200 Nm/rad (all joints)
  gains: 20.0
  k_min: 5.0                         # Buchli: minimum gain 5 for all joints
  k_max: [500.0, 500.0, 500.0, 500.0, 100.0, 100.0, 50.0]   # omega dt <= ~0.5 (wrist)
exploration:
  # Buchli: variances 1e-4 gamma^n (gains) and 10 gamma^n (trajectory) in his units.
  # Ours: gain std 0.01 * gain_unit_scale Nm/rad per weight (scale 1000: std 10 Nm/rad,
  # half the initial gains); trajectory: traj_std rad peak reference change per basis
  # function (Dmp.exploration_variances), x gamma^n like the gains.
  gain_var: 1.0e-4
  gain_unit_scale: 1000.0
  traj_std: 0.03
pi2:
  n_rollouts: 5                      # Buchli: 5 new + 5 elite rollouts per update
  n_elite: 5
  gamma: 0.99
task:
  terms:
    - {type: dmp_gain}               # (1/N) sum over all 7 joints of K_P
    - {type: door_opening, weight: 10000.0, psi_max: 0.3}
