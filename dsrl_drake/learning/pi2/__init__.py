"""PI² / PI^BB policy improvement (ask/tell), numpy only.

Implements Rey Algorithm 1 (PI^BB update, Rey Sec. 3.2) and, selectable, the
time-averaged PI² update of Buchli Table 1, with the options both papers use:
exploration annealing (Rey Alg. 1 line 11, or Buchli's gamma^n), elite reuse
(Buchli Sec. 5), the nominal policy as one of the rollouts (Rey Sec. 6) and
parameter bounds.

The learner computes the control cost itself from the visited states (Rey Alg. 1
lines 15-17), so a backend's result holds

- ``costs``: ``{name: (N_r, n_steps)}`` or ``{name: (N_r, n_situations, n_steps)}``
  per-step immediate cost components q (already multiplied by whatever weight and
  time step the task defines);
- ``terminal``: ``{name: (N_r,)}`` / ``{name: (N_r, n_situations)}``, or one array
  (component name ``"terminal"``);
- ``states``: ``(N_r, n_steps, d)`` or ``(N_r, n_situations, n_steps, d)``: the
  state at which the policy was evaluated at each step (an array with
  ``n_steps + 1`` states along time is accepted: its last state, where no control
  is applied, is dropped). Needed when R != 0 or for the time-averaged update.

Situations (several start states per rollout, Rey Sec. 3.3) are summed.

Modules: :mod:`.config` (:class:`Pi2Config`, annealing), :mod:`.update` (weights,
cost-to-go and the two update rules), :mod:`.projection` (M and the control cost),
:mod:`.control` (control matrices, the projection at visited states), :mod:`.results`
(:class:`RolloutResult`), :mod:`.learner` (:class:`Pi2Learner`), :mod:`.batched`
(the tells of lockstep learners as one computation, numba or numpy kernels),
:mod:`.seeding` (the seed streams, many at once, bit-identical to ``SeedSequence``),
:mod:`.covariance` (the covariance-adapting updates ``pibb-cma``, ``pi2-cma``, ``cma-es``
and ``cem``; docs/covariance_adaptation.md).
"""

from dsrl_drake.learning.pi2.config import Pi2Config, exploration_scale
from dsrl_drake.learning.pi2.control import (
    GmrControlModel,
    StructuredControl,
    policy_basis_activation,
)
from dsrl_drake.learning.pi2.covariance import CmaEs, CmaParameters, CovarianceState
from dsrl_drake.learning.pi2.learner import Pi2Learner
from dsrl_drake.learning.pi2.projection import (
    control_cost_per_step,
    project_noise,
    projection_matrix,
)
from dsrl_drake.learning.pi2.results import RolloutResult
from dsrl_drake.learning.pi2.update import cost_to_go, cost_weights, weights_entropy

__all__ = [
    "CmaEs",
    "CmaParameters",
    "CovarianceState",
    "GmrControlModel",
    "Pi2Config",
    "Pi2Learner",
    "RolloutResult",
    "StructuredControl",
    "control_cost_per_step",
    "cost_to_go",
    "cost_weights",
    "exploration_scale",
    "policy_basis_activation",
    "project_noise",
    "projection_matrix",
    "weights_entropy",
]
