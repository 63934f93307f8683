# The --smoke variant of optimizers.yaml: 2 seeds, 3 updates, shortened rollouts
# (tests/test_optimizers_experiment.py). Numbers are not meaningful.
seeds: 2
baseline: pibb
methods:
  pibb: {}
  pi2: {update: pi2}
  pibb-cma: {update: pibb-cma, annealing: none}
  pi2-cma: {update: pi2-cma, annealing: none}
  cma-es: {update: cma-es, annealing: none}
  cem: {update: cem, annealing: none}
tasks:
  nshape:
    kind: rey
    config: fig2_nshape.yaml
    target_fraction: 0.9
    n_updates: 3
    overrides: {scenario: {n_steps: 150}}
  constrained:
    kind: rey
    config: fig6_8_constrained_reaching.yaml
    episodic_only: true
    target_fraction: 0.9
    n_updates: 3
    overrides:                      # a fast SEDS fit (the paper's likelihood fit takes ~40 s)
      scenario: {n_steps: 40}
      policy: {n_components: 2, seds_objective: mse, demos: {n_samples: 30}}
