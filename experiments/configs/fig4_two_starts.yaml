# Rey Sec. 3.3 second experiment / App. A.2 (Fig. 4): two start states, mirrored
# demonstrations, two via-point sets; each trajectory pays the cheaper set (Eq. (40)).
# LASA N-shape demos 0-2 and their mirror image about x1 = 0 (millimetres).
name: fig4_two_starts
units: mm
seed: 0
n_updates: 200
policy:
  demos: {lasa: NShape, demos: [0, 1, 2], mirror: true}
  n_components: 6                  # not given in the paper: 3 per side
scenario:
  dt: 0.01
  n_steps: 600
  starts: [[-43.1, -44.4], [43.1, -44.4]]   # the mean demo start and its mirror image
exploration: {type: homogeneous, mu_v: 0.1, mode: relative, floor: 1.0}
pi2: {n_rollouts: 20, update: pibb, temperature: median}   # the authors' code (see fig3)
task:
  R: 0.0005
  situation_reduce: sum            # "the costs are added to obtain the cost of the roll-out"
  terms:
    - {type: goal, goal: [0.0, 0.0]}
    # left set: above the first stroke and down into the middle; right set: a different
    # arrangement (low on the right, then above the goal). The initial trajectories miss
    # them by 15.4/23.5 mm (left) and 16.0/13.8 mm (right), >= 10 % of the 98 mm workspace.
    - type: via_point_sets
      sets:
        - [[-42.0, 10.0], [-15.0, -25.0]]
        - [[22.0, -30.0], [14.0, 16.0]]
    - {type: acceleration, weight: 0.0002}
