# Buchli Sec. 5.2.1 (Figs 9-10): the 3-DOF Phantom-shaped arm (models/phantom_3dof.sdf)
# flips a light switch (models/light_switch.sdf + a double-well detent torque,
# dsrl_drake.systems.fixtures.DetentTorque of dsrl_drake.plants.fixtures.detent_torque)
# by contact; PI² learns the gain schedules only.
# Run: python experiments/buchli_switch.py [--runs R --updates U]
#
# Units: rad, s, Nm, Nm/rad (K_P = joint stiffness of Buchli Eq. (20), damping
# xi sqrt(K_P) with xi = 2 sqrt(M_ii(q0)), gravity compensated).
name: buchli_switch
n_updates: 50
snapshots: [0, 4, 30, 50]           # Buchli Fig. 10 (simulation): 0/4/30 updates
robot: {robot: phantom, gravity_compensation: true}
switch:
  # pivot on the tip's arc of the start pose (tip radius 0.173 m from the SR axis),
  # at SR azimuth -0.3 rad, 0.014 m high (the tip sphere, centre z = 0.054 m, meets the
  # lever 0.04 m above the pivot). Lever starts at -psi0 ("off").
  azimuth: -0.3
  radius: 0.173
  height: 0.014
  psi0: 0.3                          # rad: stable positions +-0.3
  # breakaway torque (Nm): tuned so that the initial gains do NOT flip the switch
  # (constant 2.0 Nm/rad: psi_N = -0.21 rad, stalled against the detent) while a
  # constant SR gain >= 2.75 does (sweep in 0.25 steps on SR only: 2.5 -> -0.12 rad,
  # 2.75 -> +0.29 rad); tau_b 0.04 flips already at 2.25, 0.06 needs 3.25.
  tau_b: 0.05
  flip_threshold: 0.0                # flipped <=> psi_N > 0 (past the barrier)
dmp:
  # No kinesthetic demonstration here: a minimum-jerk sweep of the shoulder rotation
  # from 0 to -0.2 rad in 0.6 s, then a 0.4 s hold, SFE/EB held at the start pose;
  # the reference pushes the tip through the lever's arc (the goal corresponds to a
  # lever angle of about +0.17 rad, past the barrier). DMP fitted to it (20 basis
  # functions per DOF as in Buchli, 10 for the gains).
  q0: [0.0, 0.3, 2.0]
  goal: [-0.2, 0.3, 2.0]
  move_duration: 0.6
  duration: 1.0                      # 500 steps at 500 Hz
  dt: 0.002
  n_basis: 20
  n_gain_basis: 10
  gains: 2.0                         # Nm/rad, constant initial gains (all joints)
  k_min: 2.0                         # = initial gains (Buchli)
  k_max: 30.0
exploration:
  # Buchli: gain-noise variance 1e-4 gamma^n (std 0.01) for gains 0.2-0.5 in the
  # Phantom's own (unstated) units. Our gains are Nm/rad, 2.0 at the start; we scale
  # the std by gain_unit_scale = 50: std 0.01 * 50 = 0.5 Nm/rad per gain weight
  # (variance 1e-4 * 50^2 = 0.25, x 0.98^n). Trajectory noise 0 (gains only).
  gain_var: 1.0e-4
  gain_unit_scale: 50.0
pi2:
  n_rollouts: 4                      # Buchli: 4 new + 4 elite rollouts per update
  n_elite: 4
  gamma: 0.98
task:
  terms:
    - {type: dmp_gain}               # (1/N) sum_i K_P^i per step
    - {type: switch_flipped, cost: 500.0, threshold: 0.0}
