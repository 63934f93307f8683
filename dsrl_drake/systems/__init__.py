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
"""

from .cartesian_impedance import CartesianImpedanceController
from .disturbances import DivergentForceField, HalfPlaneForce, ViscousDamping
from .gmr_policy import GmrPolicySystem, output_port_name
from .impedance import VariableImpedanceController
from .reference_integrator import DEFAULT_STATE_NAMES, ReferenceIntegrator

__all__ = ["DEFAULT_STATE_NAMES", "CartesianImpedanceController", "DivergentForceField",
           "GmrPolicySystem", "HalfPlaneForce", "ReferenceIntegrator",
           "VariableImpedanceController", "ViscousDamping", "output_port_name"]
