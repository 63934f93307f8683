"""Drake LeafSystems: thin adapters over the numpy core (never import the learner).

Port table (shared by every scenario, see ``DESIGN.md``):

- :class:`GmrPolicySystem`: in ``x_ref``; out ``v_ref`` [+ ``omega_ref``, one
  ``<name>_ref`` per extra integrated block] [+ ``stiffness``] + ``gmr_output``.
- :class:`ReferenceIntegrator`: in ``v_ref`` [+ ``omega_ref``]; out ``x_ref``
  [+ ``phi_ref``] + ``integrated_state``.
"""

from .gmr_policy import GmrPolicySystem, output_port_name
from .reference_integrator import DEFAULT_STATE_NAMES, ReferenceIntegrator

__all__ = ["DEFAULT_STATE_NAMES", "GmrPolicySystem", "ReferenceIntegrator", "output_port_name"]
