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
- Fixtures (Buchli Sec. 5.2, :class:`DetentTorque`, :class:`HingeFriction`): in ``state``
  (one joint's ``[psi, psi_dot]``); out ``generalized_force``.
- :class:`ReferenceSource` (side-by-side comparison): in ``task_state``; out ``x_ref``,
  ``v_ref``, ``stiffness``.
- :class:`WeldWrenchSensor` (the digging F/T weld, Rey Sec. 6): in ``reaction_forces``,
  ``state`` (or ``body_poses``); out ``wrench``.
"""

from dsrl_drake.systems.cartesian_impedance import CartesianImpedanceController
from dsrl_drake.systems.disturbances import DivergentForceField, HalfPlaneForce, ViscousDamping
from dsrl_drake.systems.dmp import DmpSystem
from dsrl_drake.systems.fixtures import DetentTorque, HingeFriction, JointTorqueSystem
from dsrl_drake.systems.gmr_policy import GmrPolicySystem, output_port_name
from dsrl_drake.systems.impedance import VariableImpedanceController
from dsrl_drake.systems.reference_integrator import DEFAULT_STATE_NAMES, ReferenceIntegrator
from dsrl_drake.systems.reference_source import ReferenceSource
from dsrl_drake.systems.variable_gain_pd import VariableGainPdController
from dsrl_drake.systems.wrench_sensor import WeldWrenchSensor

__all__ = ["DEFAULT_STATE_NAMES", "CartesianImpedanceController", "DetentTorque",
           "DivergentForceField", "DmpSystem", "GmrPolicySystem", "HalfPlaneForce",
           "HingeFriction", "JointTorqueSystem", "ReferenceIntegrator", "ReferenceSource",
           "VariableGainPdController", "VariableImpedanceController", "ViscousDamping",
           "WeldWrenchSensor", "output_port_name"]
