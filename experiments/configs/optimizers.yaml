# Issue 15, item 3: the optimizers on the papers' tasks (experiments/optimizers.py).
#
# Every method runs the task's own config (rollouts per update, updates, exploration,
# temperature) with only the `pi2:` overrides below, so every method gets the same
# rollouts per update and the same total budget. Tuning budget: none, for every method
# (each runs with the library defaults of its options: h = 10 / the task's temperature,
# covariance_rate 1, eigenvalue_floor 0.01, CEM elite_fraction 0.5, the standard CMA-ES
# constants); the budget is the same (zero tuning runs) for all.
#
# Cost targets are fixed before the runs: target = target_fraction x the initial
# noiseless total cost of the task (deterministic), the fractions chosen from the
# published PI^BB results of README (N-shape 295 -> 49, constrained 1.45 -> 0.49); the
# divergent-field and Buchli fractions after short pilots (below), before the 20-seed runs.
seeds: 20
baseline: pibb
methods:
  pibb: {}                                          # the task's paper options
  pi2: {update: pi2}                                # time-averaged PI², the task's annealing
  pibb-cma: {update: pibb-cma, annealing: none}
  pi2-cma: {update: pi2-cma, annealing: none}
  cma-es: {update: cma-es, annealing: none}
  cem: {update: cem, annealing: none}
tasks:
  nshape:                                           # Rey Fig. 2: 50 x 10 = 500 rollouts
    kind: rey
    config: fig2_nshape.yaml
    target_fraction: 0.25
  constrained:                                      # Rey Fig. 6-8: stable sampling (SEDS)
    kind: rey
    config: fig6_8_constrained_reaching.yaml
    episodic_only: true                             # the time-averaged updates are refused
    target_fraction: 0.4
  divergent:                                        # Rey Fig. 9-11: trajectory + stiffness
    kind: rey
    config: fig9_11_divergent_field.yaml
    target_fraction: 0.35                           # 0.5 was reached by every method after
                                                    # 10-20 rollouts in the 3-seed pilot
  buchli_joint:                                     # Buchli Fig. 3-4: DMP + gains (Drake)
    kind: buchli
    config: buchli_viapoint_jointspace.yaml
    method_overrides:                               # its paper method is PI² (Table 1)
      pibb: {update: pibb}
      pi2: {}
    target_fraction: 0.2                            # 0.5 was reached after 28 rollouts in
                                                    # a 1-seed CMA-ES pilot (640 -> 59)
