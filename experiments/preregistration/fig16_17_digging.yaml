# Pre-registration: Rey Sec. 6 (Fig. 16-17) digging claims, issue 14.
#
# Written and committed BEFORE any run of this protocol (the 5-bed results of 0.1/0.2
# are kept in results/fig16_17_digging/legacy_5beds/ and are not part of this study).
# experiments/fig16_17_digging.py reads this file, records its sha256 in every stage
# result and refuses to mix stages computed under a different version of it.
# Nothing here may change once a stage exists; a change is a new study (new version,
# new output directory).
version: 1
registered: "2026-12-18"
alpha: 0.05

# ------------------------------------------------------------------ design
# 24 settled beds (data/digging/beds/bed_<i>.npz, experiments/make_digging_data.py),
# split once, by index, before any was evaluated:
beds:
  training: [0, 1, 2, 3, 4, 5, 6, 7]          # learning only (common-bed schedule)
  selection: [8, 9, 10, 11, 12, 13]           # choose the best constant stiffness
  evaluation: [14, 15, 16, 17, 18, 19, 20, 21, 22, 23]   # every comparison
sweep:                                         # Fig. 17: demonstrated policy, uniform s
  stiffness: [50, 100, 150, 200, 250, 300, 350, 400, 500, 600]   # N/m, on all 24 beds
learning:
  config: experiments/configs/fig16_17_digging.yaml   # 10 updates x 8 rollouts, PI^BB,
                                                        # the nominal one of the 8
  overrides:                                   # the only differences from that config
    scenario: {bed_mode: update, beds_per_update: 1}   # common random numbers
    beds: training
  s0: [150, 400]                               # N/m (Rey Fig. 16)
  seeds: [0, 1, 2, 3, 4, 5, 6, 7]              # 8 per s0 (see "why 8 seeds" below)
  evaluate: evaluation                         # final policy on every evaluation bed
attribution:                                   # item 4: re-evaluate the final theta with
  beds: [14, 15, 16, 17, 18]                   # one block reset to its initial value
  blocks: [stiffness, trajectory]              # trajectory = velocity + omega outputs
variance:                                      # item 1: 8 rollouts of update 0 (seed 0,
  s0: 150                                      # s0 = 150) on each of the 8 training beds
  seed: 0
  n_assignments: 2000                          # random bed draws under bed_mode: seed

# ------------------------------------------------------------------ analysis
# Unit of analysis: one learning run (seed) -> its mean total cost (Rey Eq. (35)) over
# the 10 evaluation beds. The initial policy of s0 is the sweep's point s = s0 (the
# same deterministic policy); constants are deterministic per bed, so every paired
# difference is per seed: d_seed = mean_E(learned_seed) - mean_E(reference).
# Failed rollouts (simulator error): counted, their bed dropped from BOTH sides of
# that seed's pair; more than 2 failed beds for a seed makes the claim "undecided".
best_constant: "argmin over the sweep of the mean total cost on the selection beds"
tests:
  family:                                      # Holm over these four, one-sided,
    - {id: final_lt_initial_150, s0: 150, reference: initial}        # exact sign-flip
    - {id: final_lt_initial_400, s0: 400, reference: initial}        # (all 2^8 signs)
    - {id: learned_lt_best_constant_150, s0: 150, reference: best_constant}
    - {id: learned_lt_best_constant_400, s0: 400, reference: best_constant}
  intersection_union:                          # "learned < every constant": p = max
    - {id: learned_lt_every_constant_150, s0: 150}   # over the 10 sweep points of the
    - {id: learned_lt_every_constant_400, s0: 400}   # one-sided sign-flip p; no Holm
  descriptive:                                 # Fig. 16 directions: mean +- CI, sign
    - {id: stiffness_rises_150, s0: 150, quantity: mean_stiffness, direction: greater}
    - {id: payload_rises_150, s0: 150, quantity: payload, direction: greater}
    - {id: stiffness_falls_400, s0: 400, quantity: mean_stiffness, direction: less}
    - {id: force_falls_400, s0: 400, quantity: force, direction: less}
confidence_intervals:
  level: 0.95
  method: "crossed two-level percentile bootstrap (seeds and beds resampled independently)"
  n_boot: 10000
  seed: 0
verdicts:
  "yes": "Holm-adjusted p (IUT: p) <= alpha"
  "no": "the 95 % CI of the mean difference lies entirely on the wrong side of 0"
  "undecided": "neither: not decidable at this sample size"

# Why 8 seeds: with n seeds the exact one-sided sign-flip test cannot go below 2^-n.
# With 5 seeds (the issue's minimum) p >= 1/32 = 0.031, and Holm over the family of 4
# makes the smallest adjusted p 4/32 = 0.125 > alpha: no claim could ever be "yes".
# With 8 seeds p >= 1/256 and the smallest Holm-adjusted p is 4/256 = 0.016.
# Compute: sweep 240 + variance 64 + learning 1280 + evaluation 160 + attribution 160
# = 1904 episodes of 15 s, about 5 h on 2 cores; run over several sittings.
