# Issue 15 item 4: Gaussian recruitment. The N-shape of Rey Fig. 2 (LASA, mm) with one via
# point 38 mm above the demonstrations (their top is y = 2.3 mm; the Gaussians' 2-sd
# boxes end at y ~ 9 mm): PI^BB on the 4 demonstrated Gaussians stalls ~14 mm short of it.
name: recruitment
units: mm
seed: 0
n_updates: 100                     # 100 x 10 rollouts = 1000 rollouts per run, both arms
policy:
  demos: {lasa: NShape, demos: [0, 1, 2]}
  n_components: 4
  parameterization: delta          # Rey Eq. (12)-(13)
scenario:
  dt: 0.01
  n_steps: 600
exploration:
  type: homogeneous                # Rey Sec. 4.1, Eq. (14)-(18)
  mu_v: 0.1
  mode: relative
  floor: 1.0
pi2:
  n_rollouts: 10
  update: pibb
  temperature: median
  annealing: rey
task:
  R: 0.0005
  terms:
    - {type: goal, goal: [0.0, 0.0], weight: 1.0}
    - {type: via_points, points: [[-40.0, 40.0]], weight: 1.0}
    - {type: acceleration, weight: 0.0001}
# Read by experiments/recruitment.py (removed before load_config). Fixed before the runs.
recruitment:
  covered: 0.5         # a step is uncovered when sum_k exp(-d_k^2 / 2) < 0.5
  threshold: 0.5       # recruit when the uncovered share of the push exceeds this ...
  patience: 10         # ... for this many consecutive updates, while the noiseless
  stall: 0.05          # total cost fell by less than 5 % over them (learning has stalled)
  max_recruits: 1
  last_update: 80      # no recruitment after this update (leave updates to learn)
  prior: 0.05          # requested prior; lowered by the bound
  rel_tol: 0.05        # |f_new - f_old| <= 5 % of max |f_old| over the Gaussians' 2-sd box
