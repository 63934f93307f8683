# Issue 6, item 5: the measured side by side of the two policy families on one task.
# Smoke version of side_by_side.yaml (tests, seconds): 2 seeds, 3 updates x 3 rollouts,
# 2 s episodes, EM fit, hence unconstrained (homogeneous) GMR exploration (the SEDS-
# preserving noise of the full config needs a SEDS policy).
# Run: python experiments/side_by_side.py --smoke
# Full run: python experiments/side_by_side.py   (writes results/side_by_side/: summary.json,
#      table.md, paths.png, learning_curves.png, results.npz; ~15 min on one core)
#
# Task: reach from the start of three LASA "Angle" demonstrations (a reach over a corner,
# ~3 s) to their goal, passing a via point off the demonstrated path. Both families start
# from the same demos: the DMP (Buchli Eq. (14)-(17)) is fitted to their sample-wise mean,
# the GMR velocity field to all three by SEDS (stable, Rey Sec. 4.2; `init: em` for the
# unconstrained EM fit), then given a uniform isotropic stiffness s0 (Rey Sec. 5.3). Both
# drive the same impedance-controlled plant with one isotropic stiffness (the DMP's first
# gain schedule; its other schedule is frozen), pay the same cost (Rey Eq. (51): goal +
# via + acceleration + stiffness), and get the same budget: n_updates x (n_rollouts noisy +
# 1 noiseless) rollouts for each of n_seeds seeds. Each family learns with its paper's
# rule and exploration: Buchli's time-averaged PI² (Table 1, gamma^n decay, gain std
# ~1/12 of the initial gains) and Rey's PI^BB (median temperature, alpha = max(1/n, 0.1),
# homogeneous velocity noise 0.1 relative, stiffness noise 0.5 s0 as in Rey Sec. 5.4).
#
# Evaluation of the final theta of every seed: unperturbed and under each perturbation
# below; the GMR both open loop (Rey's integrated reference) and closed loop (the reference
# re-anchored to the measured position before each evaluation, v_ref = GMR(x)).
# Perturbation windows act on the steps whose start time t satisfies onset <= t < onset +
# duration; the hold keeps the end effector still (point mass: v = 0; iiwa: all joints
# locked); the goal shift moves the target frame (GMR: the policy's origin; DMP: its goal
# attractor) and the goal cost aims at the shifted goal.
name: side_by_side_smoke
demos: {lasa: Angle, demos: [0, 1, 2]}     # millimetres, goal at the origin, 2.5-3.1 s
n_components: 4
init: em
fit_seed: 0
n_seeds: 2
seed: 0                                     # learner of seed i: seed + i (both families)
platforms:
  # ---------------------------------------------------------------- point mass (Rey Sec. 5)
  # mm, s, kg, mN, N/m (= mN/mm); the plant of dsrl_drake.plants.point_mass (m = 0.1 kg, c = 0.1).
  - name: point_mass
    kind: point_mass
    length_unit: mm
    length_scale: 1.0
    goal: [0.0, 0.0]
    dt: 0.01
    n_steps: 200                            # 3.2 s
    s0: 10.0                                # N/m, initial stiffness / gains (Rey Sec. 5.4)
    s_min: 1.0
    s_max: 500.0
    mass: 0.1
    damping: 0.1
    n_updates: 3
    n_rollouts: 3
    task:
      terms:                                # Rey Eq. (51) in mm (1 paper unit = 5 mm)
        - {type: goal, goal: [0.0, 0.0], weight: 0.04}
        # 7.3 mm off the mean demonstration, outside the descending leg
        - {type: via_points, points: [[-7.0, 31.0]], weight: 0.04}
        - {type: acceleration, weight: 2.0e-4}
        - {type: stiffness, weight: 2.0e-4, dims: 2}
    perturbations:
      # 100 mN down for 0.3 s from t = 1 s (near the corner): f/s0 = 10 mm at s0
      - {name: push, push: {force: [0.0, -100.0], onset: 1.0, duration: 0.3}}
      - {name: hold, hold: {onset: 1.0, duration: 0.5}}
      # the goal moves 8 mm right and 8 mm down at t = 1.5 s
      - {name: goal_shift, goal_shift: {offset: [8.0, -8.0], onset: 1.2}}
    dmp: {n_basis: 10, traj_std: 1.0, gain_std: 0.8, pi2: {gamma: 0.99}}
    gmr:
      exploration: {type: homogeneous, mu_v: 0.1, mode: relative, floor: 1.0,
                    block_scales: {stiffness: {mu: 5.0, mode: absolute}}}
      pi2: {}
      closed_loop_anchor: 1.0
  # --------------------------------------------------------- iiwa 14 in task space (Drake)
  # m, s, N, N/m. The demos scaled by 4 mm/mm (0.26 m workspace) in the world x-z plane,
  # goal (0.6, 0.3) m, start (0.424, 0.293) m, flange pointing down (pitch held), arm in the
  # x-z plane (IK on joints 2, 4, 6), Cartesian impedance with modal damping, 100 Hz. The
  # costs keep the point mass's relative weights: squared lengths / 0.004^2, acceleration
  # / 0.004, stiffness x 10/300 (s0 = 300 N/m), forces x 0.12 N/mN (push displacement f/s0
  # = 0.04 m = 10 mm x 4).
  - name: iiwa
    kind: iiwa
    length_unit: m
    length_scale: 0.004
    goal: [0.6, 0.3]
    dt: 0.01
    n_steps: 200
    s0: 300.0
    s_min: 50.0
    s_max: 2000.0
    n_updates: 3
    n_rollouts: 3
    task:
      terms:
        - {type: goal, goal: [0.6, 0.3], weight: 2500.0}
        - {type: via_points, points: [[0.572, 0.424]], weight: 2500.0}
        - {type: acceleration, weight: 0.05}
        - {type: stiffness, weight: 6.67e-6, dims: 2}
    perturbations:
      - {name: push, push: {force: [0.0, -12.0], onset: 1.0, duration: 0.3}}
      - {name: hold, hold: {onset: 1.0, duration: 0.5}}
      - {name: goal_shift, goal_shift: {offset: [0.032, -0.032], onset: 1.2}}
    dmp: {n_basis: 10, traj_std: 0.004, gain_std: 25.0, pi2: {gamma: 0.99}}
    gmr:
      exploration: {type: homogeneous, mu_v: 0.1, mode: relative, floor: 0.004,
                    block_scales: {stiffness: {mu: 150.0, mode: absolute}}}
      pi2: {}
      closed_loop_anchor: 1.0
