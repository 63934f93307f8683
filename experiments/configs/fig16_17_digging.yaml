# Rey Sec. 6 (Fig. 16-17): learn the scooping motion and its stiffness on the iiwa in
# gravel. One learning run: `dsrl learn experiments/configs/fig16_17_digging.yaml`;
# the protocol (2 x s0, the Fig. 17 sweep, evaluation on every bed, several seeds):
# `python experiments/fig16_17_digging.py`.
#
# Units: m, rad, s, N. The scene (pebbles, beds, controller, episode, the Eq. (35)
# weights and W_target) is diagrams/digging_scenario.yaml; `task: {}` takes its cost.
name: fig16_17_digging
units: m
seed: 0
n_updates: 10                          # Rey Sec. 6: ten updates of eight rollouts
backend: drake
parallel: pool                         # one diagram per worker process, reset per rollout
workers: null                          # default: the cores
policy:
  demos: {file: data/digging/demos.npz}   # the scripted teacher's 5 demos (goal-centred)
  n_components: 4                      # N_G = 4
  n_in: 2                              # GMR input: position only (Rey Eq. (36))
  extra_names: [omega]                 # outputs: v_ref (2), omega_ref (1), s (1)
  fit_seed: 1
  default_stiffness: 150.0             # s0 (N/m): the first experiment; the second 400
task: {}                               # Rey Eq. (35) of the scenario config
scenario:
  type: digging
  digging: diagrams/digging_scenario.yaml
  bed_mode: seed                       # each rollout on bed (rollout seed mod 5)
exploration:
  type: homogeneous                    # Rey Sec. 4.1 on the position inputs
  mode: relative
  # theta's noise is constant over a rollout and the EM-fitted scoop field does not
  # contract: a velocity bias of 5 % of the GMR speed moves the reference by a median
  # 5 cm (x1) / 8 cm (x2) / 0.46 rad (phi) off the nominal over the 15 s (numpy
  # reference rollouts of update 0), enough to drive the blade into the box floor
  # (force cost ~35 on average in a first try); 1 % gives 1.8 cm / 3.7 cm / 0.13 rad.
  # The stiffness, not integrated, takes the large share of the exploration.
  mu_v: 0.01                           # velocity noise: 1 % of the GMR speed at each centre
  floor: 0.05                          # m: |mu_d| floor (centres near the goal)
  block_scales:                        # own units, own scales (relative to the output)
    omega: {mu: 0.01, mode: relative}  # 1 % of the angular rate
    stiffness: {mu: 0.25, mode: relative}   # 25 % of s at each centre: ~40 N/m at s0 = 150
pi2:
  n_rollouts: 8
  include_nominal: true                # the previous nominal policy is one of the 8 (Rey Sec. 6)
  update: pibb                         # Rey Alg. 1
  temperature: median                  # lambda from (median - min): robust to one bad bed
