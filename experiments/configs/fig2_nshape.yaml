# Rey Sec. 3.3 / App. A.1: via-point refinement of the N-shape (LASA, millimetres).
name: fig2_nshape
units: mm
seed: 0
n_updates: 50
policy:
  demos: {lasa: NShape, demos: [0, 1, 2]}
  n_components: 4
  parameterization: delta          # Rey Eq. (12)-(13)
scenario:
  dt: 0.01                         # s, the policy time step (costs are summed at it)
  n_steps: 600                     # 6 s (the demos last ~5 s)
  # starts: default = the mean start of the demos, (-43.1, -44.4) mm
exploration:
  type: homogeneous                # Rey Sec. 4.1, Eq. (14)-(18)
  mu_v: 0.1                        # "mean norm of 0.1" (App. A.1) ...
  mode: relative                   # ... relative to the local GMR speed (authors' code)
  floor: 1.0                       # mm, floor on |mu_d^k|
pi2:
  n_rollouts: 10
  update: pibb
  # lambda = (median S - min S) / 10, the normalisation of the authors' published code;
  # Rey Alg. 1 line 19 uses (max S - min S) / 10, which a single diverging rollout
  # (common with the unconstrained GMR) turns into near-uniform weights. fig3 reports both.
  temperature: median
  annealing: rey                   # alpha = max(1/n_iter, 0.1) (Alg. 1 line 11)
task:
  R: 0.0005                        # Eq. (39)
  terms:
    - {type: goal, goal: [0.0, 0.0], weight: 1.0}
    # the initial reference misses them by 12.9 and 11.2 mm (> 10 % of the 65 mm workspace)
    - {type: via_points, points: [[-36.0, 8.0], [-10.0, -50.0]], weight: 1.0}
    - {type: acceleration, weight: 0.0001}
