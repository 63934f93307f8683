"""dsrl_drake: time-invariant dynamical-system policies with learned stiffness, in Drake.

The public API, by layer (``docs/ARCHITECTURE.md``)::

    from dsrl_drake import load_lasa, GmrPolicy, rollout          # demos, policies
    from dsrl_drake import Pi2Config, Pi2Learner, DiagonalNoise   # learning
    from dsrl_drake import GmrPolicySystem, ReferenceIntegrator   # Drake LeafSystems
    from dsrl_drake import build_reference_diagram, run_learning  # scenarios, runs

Names are resolved lazily: importing ``dsrl_drake`` (or any numpy layer) does not
import pydrake; the Drake names import it when first used.
"""

from __future__ import annotations

from dsrl_drake.core.lazy import lazy_exports

__version__ = "0.2.0.dev0"  # = pyproject.toml (tests/test_packaging.py)

#: public name -> the subpackage exporting it
_API: dict[str, str] = {}
for _module, _names in {
    "dsrl_drake.demos": ("Demonstrations", "load_lasa"),
    "dsrl_drake.policies": ("GmrPolicy", "rollout", "fit_seds", "fit_seds_demos", "Dmp",
                            "random_gmr_policy"),
    "dsrl_drake.learning": ("Pi2Config", "Pi2Learner", "RolloutResult", "DiagonalNoise",
                            "StableNoise", "homogeneous_variances", "Task", "CostTerm",
                            "TrajectoryBatch", "register_term"),
    "dsrl_drake.plants": ("PointMassConfig", "simulate_impedance"),
    "dsrl_drake.rollouts": ("BackendSpec", "NumpyReferenceBackend", "ProcessPoolBackend",
                            "RolloutBackend", "run_each"),
    "dsrl_drake.systems": ("CartesianImpedanceController", "DetentTorque",
                           "DivergentForceField", "DmpSystem", "GmrPolicySystem",
                           "HalfPlaneForce", "HingeFriction", "JointTorqueSystem",
                           "ReferenceIntegrator", "ReferenceSource", "VariableGainPdController",
                           "VariableImpedanceController", "ViscousDamping", "WeldWrenchSensor"),
    "dsrl_drake.scenarios": ("build_reference_diagram", "simulate_reference",
                             "DrakeReferenceBackend", "build_point_mass_diagram",
                             "build_joint_pd_diagram", "build_iiwa_task_diagram",
                             "build_digging_diagram", "DiggingBackend", "load_digging_config"),
    "dsrl_drake.runs": ("RunConfig", "load_config", "build_problem", "train", "run_learning",
                        "run_protocol", "RunDir", "ScenarioRecord", "register_scenario",
                        "get_scenario"),
    "dsrl_drake.resources": ("resource_path", "config_path"),
}.items():
    for _name in _names:
        _API[_name] = _module

__all__ = ["__version__", *sorted(_API)]

__getattr__, __dir__ = lazy_exports(globals(), _API)
