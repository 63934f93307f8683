"""Drake LeafSystems: thin adapters over the numpy core (never import the learner).

Port table (shared by every scenario, see ``DESIGN.md``):

- :class:`GmrPolicySystem`: in ``x_ref``; out ``v_ref`` [+ ``omega_ref``, one
  ``<name>_ref`` per extra integrated block] [+ ``stiffness``] + ``gmr_output``.
- :class:`ReferenceIntegrator`: in ``v_ref`` [+ ``omega_ref``]; out ``x_ref``
  [+ ``phi_ref``] + ``integrated_state``.
- :class:`VariableImpedanceController` (point mass, Rey Eq. (33)): in ``x_ref``, ``v_ref``,
  ``stiffness``, ``state``; out ``actuation``, ``applied_stiffness``.
- :class:`CartesianImpedanceController` (iiwa, Rey Sec. 6): in ``x_ref``, ``phi_ref``,
  ``v_ref``, ``omega_ref``, ``stiffness``, ``state``; out ``actuation``, ``task_state``,
  ``applied_stiffness``.
- Disturbances (:class:`DivergentForceField`, :class:`HalfPlaneForce`,
  :class:`ViscousDamping`): in ``state``; out ``generalized_force``.
- :class:`DmpSystem` (Buchli Eq. (14)-(22)): out ``q_d``, ``qd_d``, ``K_P``, ``phase``.
- :class:`VariableGainPdController` (Buchli Eq. (20)): in ``q_d``, ``qd_d``, ``K_P``,
  ``state``; out ``actuation``, ``applied_gains``, ``feedforward``.
"""

from dsrl_drake.systems.cartesian_impedance import CartesianImpedanceController
from dsrl_drake.systems.disturbances import DivergentForceField, HalfPlaneForce, ViscousDamping
from dsrl_drake.systems.dmp import DmpSystem
from dsrl_drake.systems.gmr_policy import GmrPolicySystem, output_port_name
from dsrl_drake.systems.impedance import VariableImpedanceController
from dsrl_drake.systems.reference_integrator import DEFAULT_STATE_NAMES, ReferenceIntegrator
from dsrl_drake.systems.variable_gain_pd import VariableGainPdController

__all__ = ["DEFAULT_STATE_NAMES", "CartesianImpedanceController", "DivergentForceField",
           "DmpSystem", "GmrPolicySystem", "HalfPlaneForce", "ReferenceIntegrator",
           "VariableGainPdController", "VariableImpedanceController", "ViscousDamping",
           "output_port_name"]
