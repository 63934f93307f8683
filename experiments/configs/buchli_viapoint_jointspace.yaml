# Buchli Sec. 5.1.1 (Figs 3-4): the 3-DOF Phantom-shaped arm (models/phantom_3dof.sdf)
# passes three joint-space via points; PI² (Buchli Table 1) learns the DMP reference
# and the gain schedules together.
# Run: python experiments/buchli_viapoint_jointspace.py [--runs R --updates U]
#
# Units: rad, s, Nm, Nm/rad. K_P is the joint stiffness of Eq. (20) in Nm/rad, the damping
# is xi sqrt(K_P) with xi = 2 sqrt(M_ii(q0)) (critical damping of each joint at the start
# pose; M_ii(q0) = [0.0121, 0.0149, 0.0066] kg m^2 for SR, SFE, EB), gravity compensated
# by T_ff = -tau_g(q). The arm's moving mass is 0.9 kg (turret 0.4, two 0.21 m links of
# 0.25 kg each incl. the 0.1 kg gimbal at the tip): 6 Nm/rad gives 20-30 rad/s.
name: buchli_viapoint_jointspace
n_updates: 100                       # Buchli: 100 updates x 4 rollouts
snapshots: [0, 30, 100]
robot: {robot: phantom, gravity_compensation: true}
dmp:
  q0: [0.0, 0.3, 2.0]                # rad (SR, SFE, EB), Buchli Sec. 5.1.1
  goal: [-0.6, 0.8, 1.4]
  duration: 2.0                      # s: 1000 steps at the 500 Hz servo rate
  dt: 0.002
  n_basis: 10                        # per DOF, trajectory and gains (not given by Buchli)
  gains: 6.0                         # Nm/rad, constant initial gains (Buchli)
  k_min: 1.0                         # Nm/rad, lower gain bound (note 3; 1/6 of the initial)
  k_max: 30.0                        # Nm/rad, upper bound (5x initial; omega dt <= 0.14)
exploration:
  # Buchli gives no via-point variances. traj_std: one trajectory weight's noise moves the
  # reference of its DOF by 0.01 rad at its peak (per-basis variances from the DMP's
  # sensitivity); gain_std: 0.5 Nm/rad per gain weight (1/12 of the initial gains).
  # Chosen from a 3-setting sweep on seed 0 (one run, 100 updates; final noiseless via /
  # gain cost): traj_std/gain_std 0.02/1.0: 20.8 / 15.9; 0.02/0.5: 33.6 / 12.3;
  # 0.01/0.5: 7.7 / 12.0.
  traj_std: 0.01
  gain_std: 0.5
pi2:
  n_rollouts: 4                      # Buchli: 4 noisy rollouts per update
  gamma: 0.99                        # exploration variance x gamma^n (Table 1)
  n_elite: 0                         # no elite reuse in the via-point experiments
task:
  terms:                             # Buchli Eq. (23) with W_gain = W_acc = 1/N, W_via = 2000
    - {type: dmp_gain}               # (1/N) sum_i K_P^i per step (applied, clipped gains)
    - {type: ee_acceleration}        # (1/N) ||xdd|| of the tip (frame "tip"), m/s^2
    - type: timed_via                # Eq. (24): |q_SR + 0.2| at 0.4 s, |q_SFE - 0.4| at
      times: [0.4, 0.8, 1.2]         # 0.8 s, |q_EB - 1.5| at 1.2 s (measured joints)
      targets: [[-0.2], [0.4], [1.5]]
      indices: [[0], [1], [2]]
      weight: 2000.0
via_joints: [[0], [1], [2]]
