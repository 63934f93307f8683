# Rey Sec. 4.3 / App. B (Fig. 6-8): reach a goal inside a box open at the top, from a
# start below-left of it, with the shortest path; hitting a wall stops the motion.
# Unit-less workspace like the paper's (about 8 x 8). Our box, start and goal:
#   goal (0, 0); walls left [-1.2,-1.0]x[-1.2,0.8], right [1.0,1.2]x[-1.2,0.8],
#   bottom [-1.2,1.2]x[-1.2,-1.0]; start (-3.5, -3.0).
# The minimal path length (the 8.815 of App. B) recomputed for this geometry with
# dsrl_drake.learning.costs.min_path_length is 5.9225 (see the experiment's summary).
name: fig6_8_constrained_reaching
units: unit-less
seed: 0
n_updates: 40                     # 40 x 10 = the paper's ~400 rollouts
policy:
  demos: {file: ../data/constrained_reaching_demos.npz}   # made by the experiment script
  n_components: 3
  init: seds
  seds_objective: likelihood
  fit_seed: 0
scenario:
  dt: 0.1                         # App. B: 15 s, dt = 0.1, N_t = 150
  n_steps: 150
  starts: [[-3.5, -3.0]]
  obstacle:
    - {lower: [-1.2, -1.2], upper: [-1.0, 0.8]}
    - {lower: [1.0, -1.2], upper: [1.2, 0.8]}
    - {lower: [-1.2, -1.2], upper: [1.2, -1.0]}
exploration:
  type: stable                    # Rey Sec. 4.2; the comparison uses type: homogeneous
  base: homogeneous
  mu_v: 0.2
  mode: relative
  floor: 0.5
  margin: 1.0e-6
pi2: {n_rollouts: 10, update: pibb, temperature: median}
task:
  R: 0.001                        # Eq. (41)
  terms:
    - {type: goal, goal: [0.0, 0.0], weight: 10.0}
    - {type: acceleration, weight: 0.01}
    - {type: path_length, weight: 1.0, min_length: 5.9225}
