# Buchli Sec. 5.1.2 (Figs 5-7) on the KUKA iiwa 14 (models/iiwa14_primitive.sdf, 7 DOF;
# Buchli's 6-DOF KUKA LWR): the end effector (the flange origin, frame iiwa_flange) passes
# a task-space via point at t = 0.5 s; PI² learns the seven DMP references and gain
# schedules together (14 function approximators).
# Run: python experiments/buchli_viapoint_taskspace.py [--runs R --updates U]
#
# Units: rad, s, Nm, Nm/rad, m. K_P in Nm/rad (Eq. (20)); damping xi sqrt(K_P) with
# xi = 2 sqrt(M_ii(q0)) (critical per joint at the start pose; M_ii(q0) = [4.23, 4.61, 0.38,
# 0.83, 0.020, 0.017, 0.001] kg m^2 from the published iiwa 14 inertias), gravity
# compensated (72 Nm on joint 2 at the start). With Buchli's 60 Nm/rad the natural
# frequencies sqrt(K_P / M_ii) of joints 1-2 are ~3.7 rad/s: a compliant arm; at the
# initial gains the flange misses the via point by 0.285 m, the reference by 0.147 m.
name: buchli_viapoint_taskspace
n_updates: 100                        # Buchli: 100 updates x 4 rollouts
snapshots: [0, 30, 100]
robot: {robot: iiwa, gravity_compensation: true}
dmp:
  # Start and goal: the via point's IK solution q_v = [0.404, 1.343, 0.002, -0.846, 0,
  # 0.743, 0] (smallest singular value of the position Jacobian 0.22) plus/minus
  # a = [0.6, -0.1, 0.2, 0.2, 0.3, -0.2, 0.4], offset by delta = [0, -0.2, 0, 0, 0, 0.41, 0]
  # (rounded): the minimum-jerk reference passes (0.688, 0.291, 0.247) m at t = 0.5 s,
  # 0.147 m above the via point; every joint moves (a DMP cannot shape a joint with
  # g = q0, Eq. (16)). Flange at the start (0.354, 0.740, 0.431) m, at the goal
  # (0.600, -0.245, 0.141) m; all joints >= 0.74 rad inside their limits.
  q0: [1.0, 1.04, 0.2, -0.65, 0.3, 0.95, 0.4]
  goal: [-0.2, 1.24, -0.2, -1.05, -0.3, 1.35, -0.4]
  duration: 1.0                       # s: 500 steps at 500 Hz
  dt: 0.002
  n_basis: 10
  # Buchli's [60, 60, 60, 60, 25, 6] for joints 1-6; joint 7 (flange roll, which does not
  # move the flange origin) gets 6 like the last wrist joint of the paper's list.
  gains: [60.0, 60.0, 60.0, 60.0, 25.0, 6.0, 6.0]
  k_min: [12.0, 12.0, 12.0, 12.0, 5.0, 1.2, 1.2]        # 1/5 of the initial gains
  k_max: [300.0, 300.0, 300.0, 300.0, 125.0, 30.0, 30.0]  # 5x; omega dt <= 0.35 (joint 7)
exploration:
  traj_std: 0.01                      # rad per basis function (as the joint-space experiment)
  gain_std: [5.0, 5.0, 5.0, 5.0, 2.0, 0.5, 0.5]          # 1/12 of the initial gains
pi2: {n_rollouts: 4, gamma: 0.99, n_elite: 0}
task:
  terms:                              # Buchli Eq. (23), (25)
    - {type: dmp_gain}                # (1/N) sum over all 7 joints of K_P
    - {type: ee_acceleration}         # (1/N) ||xdd|| of the flange, m/s^2
    - type: timed_via                 # 2000 |x(0.5 s) - [0.7, 0.3, 0.1]| (m)
      times: [0.5]
      targets: [[0.7, 0.3, 0.1]]
      signal: ee
      weight: 2000.0
via_joints: [[0, 1, 2, 3, 4, 5]]      # report the gains of joints 1-6 at t = 0.5 s
