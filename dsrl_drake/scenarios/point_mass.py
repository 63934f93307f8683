"""The impedance-controlled point mass of Rey Sec. 5 as a Drake Diagram, and its backends.

Diagram (Rey Eq. (29)-(34), (50))::

    ReferenceIntegrator --x_ref--> GmrPolicySystem --v_ref--> ReferenceIntegrator
         |  x_ref                      | v_ref, stiffness
         v                             v
    VariableImpedanceController <------+          (or a constant stiffness source)
         ^ state            | actuation
         |                  v
         +------------ MultibodyPlant (discrete, time_step = dt) <-- applied generalized
         |                  | state                                  force = Adder(
         +--> DivergentForceField / HalfPlaneForce / ViscousDamping ---->  field, half-plane,
                                                                           damping)
    loggers (period dt): integrator ``integrated_state`` (x_ref), plant state [q, v],
    controller ``applied_stiffness`` and ``actuation``.

The plant is the SDF ``models/point_mass_2d.sdf``: a body on two prismatic joints
(world x, then world y) in the horizontal plane, so q = [x1, x2] is the body's
position in the world frame and gravity (along -z) does no work. The SDF's mass
is 1; :func:`build_point_mass_diagram` sets the body's mass to ``cfg.mass`` in the
Context (``RigidBody.SetMass``) before saving the default Context, so every
rollout (which restores that Context) uses ``cfg.mass`` -- the same m as the
controller's damping rule. The plant's world frame is the policy's goal-centred
frame (LASA: the dataset frame, goal at the origin); starts, the nominal path of
the field and the half-plane are given in it.

Timing: every system runs at ``dt`` with offset 0. The Drake step from
``t_{i-1}`` to ``t_i`` evaluates the policy at ``x^ref_{i-1}``, the controller
and the forces at ``q_{i-1}, v_{i-1}`` and then applies the integrator's and the
plant's discrete updates together, which is the explicit reading of Rey
Eq. (29)-(33) (``ERRATA.md``) and :func:`dsrl_drake.plants.point_mass.simulate_impedance`
(equal to round-off, tested to 1e-9). The loggers publish at ``k dt`` before the
update of that time, so sample k is the state after k steps; advancing to
``n_steps dt`` gives ``n_steps + 1`` samples (as in
:mod:`dsrl_drake.scenarios.reference_2d`), and the stiffness / actuation samples
0..n-1 are the ones applied in steps 1..n.

theta is the numeric parameter ``policy_system.theta_index``; the start state is the
integrator's discrete state and the plant's ``[q, v]``; the situation (disturbances
on/off) is the disturbance systems' ``scale`` parameters. Build once, reset per
rollout (:func:`simulate_point_mass`).

Backends: :class:`DrakePointMassBackend` (the diagram, looped by
:func:`dsrl_drake.rollouts.runner.run_each`) and its vectorized numpy twin
:class:`NumpyPointMassBackend`; both fail a rollout the same way (NaN-filled,
``failed``) and give their picklable spec with ``worker_spec()``
(:func:`point_mass_spec`, factory :func:`build_point_mass_backend`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput, VectorLogSink

from dsrl_drake.core.checks import as_float_array
from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.plants.point_mass import (
    DivergentFieldSpec,
    HalfPlaneSpec,
    PointMassConfig,
    Situation,
    expand_situations,
    simulate_impedance,
)
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.resources import resource_path
from dsrl_drake.rollouts.base import as_gmr_policy, check_kind, check_thetas
from dsrl_drake.rollouts.runner import mark_failed, run_each, situation_indices
from dsrl_drake.rollouts.spec import BackendSpec
from dsrl_drake.systems.context import sub_contexts
from dsrl_drake.systems.disturbances import DivergentForceField, HalfPlaneForce, ViscousDamping
from dsrl_drake.systems.gmr_policy import GmrPolicySystem
from dsrl_drake.systems.impedance import VariableImpedanceController
from dsrl_drake.systems.reference_integrator import ReferenceIntegrator

__all__ = [
    "DEFAULT_MODEL_PATH",
    "DivergentFieldSpec",
    "DrakePointMassBackend",
    "HalfPlaneSpec",
    "NumpyPointMassBackend",
    "PointMassConfig",
    "PointMassDiagram",
    "Situation",
    "build_point_mass_backend",
    "build_point_mass_diagram",
    "point_mass_spec",
    "simulate_point_mass",
]

#: The repository's point-mass model (two prismatic joints in the horizontal plane).
DEFAULT_MODEL_PATH = resource_path("models", "point_mass_2d.sdf")
#: Body and joint names in the model.
BODY_NAME = "point"
JOINT_NAMES = ("x1", "x2")
DIMS = 2


@dataclass
class PointMassDiagram:
    """A built point-mass diagram and what a rollout needs to reuse it.

    Attributes
    ----------
    diagram : Diagram
    plant : MultibodyPlant
        Discrete (``time_step = cfg.dt``), state ``[q1, q2, v1, v2]``.
    policy_system : GmrPolicySystem
        Holds theta (numeric parameter ``theta_index``).
    integrator : ReferenceIntegrator
        Holds ``x^ref``.
    controller : VariableImpedanceController
    field, half_plane : DivergentForceField, HalfPlaneForce or None
        Present if the config has them; switched by their ``scale`` parameter.
    damping : ViscousDamping
    loggers : dict[str, VectorLogSink]
        ``"x_ref"``, ``"state"``, ``"stiffness"``, ``"actuation"``.
    simulator : Simulator
    context, default_context : Context
        The simulator's root Context and the saved copy restored per rollout
        (holds the body mass ``cfg.mass`` and the default theta).
    cfg : PointMassConfig
    policy : GmrPolicy
    n_stiffness : int
    """

    diagram: Diagram
    plant: MultibodyPlant
    policy_system: GmrPolicySystem
    integrator: ReferenceIntegrator
    controller: VariableImpedanceController
    field: DivergentForceField | None
    half_plane: HalfPlaneForce | None
    damping: ViscousDamping
    loggers: dict[str, VectorLogSink]
    simulator: Simulator
    context: Context
    default_context: Context
    cfg: PointMassConfig
    policy: Any
    n_stiffness: int
    _sub: dict[str, Context] = dc_field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._sub = sub_contexts(self.context, {
            "policy": self.policy_system, "integrator": self.integrator, "plant": self.plant,
            "field": self.field, "half_plane": self.half_plane})
        self._log_contexts = sub_contexts(self.context, self.loggers)

    @property
    def plant_context(self) -> Context:
        """The plant's Context inside :attr:`context`."""
        return self._sub["plant"]

    def reset(self, x0: Sequence[float], theta: Sequence[float] | None = None,
              situation: Situation | None = None, v0: Sequence[float] | None = None) -> None:
        """Restore the default Context, then set theta, the start and the situation.

        The reference and the plant start at ``x0`` (plant velocity ``v0``, default 0);
        the disturbance scales come from ``situation`` (default: all on). Logs are
        cleared.
        """
        x0 = as_float_array("x0", x0, ndim=1, shape=(DIMS,))
        v0 = np.zeros(DIMS) if v0 is None else as_float_array("v0", v0, ndim=1, shape=(DIMS,))
        situation = Situation() if situation is None else situation
        if not isinstance(situation, Situation):
            raise TypeError(f"situation must be a Situation, got {type(situation).__name__}")
        self.context.SetTimeStateAndParametersFrom(self.default_context)
        if theta is not None:
            self.policy_system.set_theta(self._sub["policy"], theta)
        self.integrator.set_initial_state(self._sub["integrator"], x0)
        self.plant.SetPositionsAndVelocities(self._sub["plant"], np.concatenate([x0, v0]))
        if self.field is not None:
            self.field.set_scale(self._sub["field"], situation.field_scale)
        if self.half_plane is not None:
            self.half_plane.set_scale(self._sub["half_plane"], situation.half_plane_scale)
        for k, logger in self.loggers.items():
            logger.GetMutableLog(self._log_contexts[k]).Clear()


def _load_plant(builder: DiagramBuilder, cfg: PointMassConfig) -> MultibodyPlant:
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=cfg.dt), builder)
    path = Path(cfg.model_path) if cfg.model_path is not None else DEFAULT_MODEL_PATH
    if not path.is_file():
        raise FileNotFoundError(f"point-mass model not found: {path}")
    Parser(plant).AddModels(str(path))
    plant.Finalize()
    # The wiring below assumes q = [x1, x2], v = [x1dot, x2dot], u on [x1, x2].
    if plant.num_positions() != DIMS or plant.num_velocities() != DIMS:
        raise ValueError(f"{path}: the point mass must have {DIMS} positions and velocities, "
                         f"got {plant.num_positions()} and {plant.num_velocities()}")
    for i, name in enumerate(JOINT_NAMES):
        joint = plant.GetJointByName(name)
        if joint.position_start() != i or joint.velocity_start() != i:
            raise ValueError(f"{path}: joint {name!r} must be coordinate {i}")
    if not np.array_equal(plant.MakeActuationMatrix(), np.eye(DIMS)):
        raise ValueError(f"{path}: the actuators must drive {JOINT_NAMES} in order")
    return plant


def build_point_mass_diagram(policy: GmrPolicy, cfg: PointMassConfig | None = None, *,
                             meshcat: Any = None) -> PointMassDiagram:
    """Build policy + integrator + impedance controller + point mass + forces, once.

    Parameters
    ----------
    policy : GmrPolicy
        2 inputs (goal-centred position), a ``velocity`` block and, unless
        ``cfg.fixed_stiffness`` is given, a ``stiffness`` block of size 1 (isotropic)
        or 2 (diagonal).
    cfg : PointMassConfig, optional
        Default ``PointMassConfig()``.
    meshcat : pydrake.geometry.Meshcat, optional
        If given, a Meshcat visualizer is added (for recordings; slower).

    Returns
    -------
    PointMassDiagram
    """
    cfg = PointMassConfig() if cfg is None else cfg
    if not isinstance(cfg, PointMassConfig):
        raise TypeError(f"cfg must be a PointMassConfig, got {type(cfg).__name__}")
    if int(policy.n_in) != DIMS or int(policy.n_integrated) != DIMS:
        raise ValueError(f"the point mass needs a policy with {DIMS} inputs and no extra "
                         f"integrated blocks, got n_in = {policy.n_in}, blocks = "
                         f"{policy.blocks}")
    n_s = cfg.stiffness_size(policy, DIMS)
    dt = cfg.dt
    builder = DiagramBuilder()
    plant = _load_plant(builder, cfg)
    policy_system = builder.AddNamedSystem("policy", GmrPolicySystem(policy))
    integrator = builder.AddNamedSystem("integrator",
                                        ReferenceIntegrator.from_policy(policy, dt))
    controller = builder.AddNamedSystem("controller", VariableImpedanceController(
        cfg.mass, DIMS, cfg.s_min, cfg.s_max, n_stiffness=n_s))
    builder.Connect(integrator.get_state_output_port("velocity"),
                    policy_system.get_x_ref_input_port())
    builder.Connect(policy_system.get_block_output_port("velocity"),
                    integrator.get_rate_input_port("velocity"))
    builder.Connect(integrator.get_state_output_port("velocity"),
                    controller.get_x_ref_input_port())
    builder.Connect(policy_system.get_block_output_port("velocity"),
                    controller.get_v_ref_input_port())
    if "stiffness" in policy_system.port_names:
        builder.Connect(policy_system.get_block_output_port("stiffness"),
                        controller.get_stiffness_input_port())
    else:
        source = builder.AddNamedSystem("fixed_stiffness",
                                        ConstantVectorSource(np.asarray(cfg.fixed_stiffness)))
        builder.Connect(source.get_output_port(), controller.get_stiffness_input_port())
    state = plant.get_state_output_port()
    builder.Connect(state, controller.get_state_input_port())
    builder.Connect(controller.get_actuation_output_port(), plant.get_actuation_input_port())

    forces = []
    field_sys = half_sys = None
    if cfg.field is not None:
        spec = cfg.field
        if spec.path_array.shape[1] != DIMS:
            raise ValueError(f"cfg.field.path must hold {DIMS}-D points")
        field_sys = builder.AddNamedSystem("field", DivergentForceField(
            spec.path_array, spec.gain, segments=spec.segments))
        forces.append(field_sys)
    if cfg.half_plane is not None:
        hp = cfg.half_plane
        if len(hp.force) != DIMS:
            raise ValueError(f"cfg.half_plane.force must have {DIMS} entries")
        half_sys = builder.AddNamedSystem("half_plane",
                                          HalfPlaneForce(hp.force, hp.normal, hp.offset))
        forces.append(half_sys)
    damping = builder.AddNamedSystem("damping", ViscousDamping(cfg.damping, DIMS))
    forces.append(damping)  # last: the sum is (field + half-plane) + damping, as in numpy
    for f in forces:
        builder.Connect(state, f.get_state_input_port())
    applied = plant.get_applied_generalized_force_input_port()
    if len(forces) == 1:
        builder.Connect(damping.get_force_output_port(), applied)
    else:
        adder = builder.AddNamedSystem("external_forces", Adder(len(forces), DIMS))
        for i, f in enumerate(forces):
            builder.Connect(f.get_force_output_port(), adder.get_input_port(i))
        builder.Connect(adder.get_output_port(), applied)

    loggers = {
        "x_ref": LogVectorOutput(integrator.get_state_output_port("velocity"), builder, dt),
        "state": LogVectorOutput(state, builder, dt),
        "stiffness": LogVectorOutput(controller.get_applied_stiffness_output_port(),
                                     builder, dt),
        "actuation": LogVectorOutput(controller.get_actuation_output_port(), builder, dt),
    }
    for name, logger in loggers.items():
        logger.set_name(f"{name}_logger")
    if meshcat is not None:
        from pydrake.visualization import AddDefaultVisualization

        AddDefaultVisualization(builder, meshcat)
    diagram = builder.Build()
    diagram.set_name("point_mass_2d")
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.GetBodyByName(BODY_NAME).SetMass(plant_context, cfg.mass)
    return PointMassDiagram(
        diagram=diagram, plant=plant, policy_system=policy_system, integrator=integrator,
        controller=controller, field=field_sys, half_plane=half_sys, damping=damping,
        loggers=loggers, simulator=simulator, context=context,
        default_context=context.Clone(), cfg=cfg, policy=policy, n_stiffness=n_s)


def simulate_point_mass(handle: PointMassDiagram, theta: Sequence[float] | None,
                        x0: Sequence[float], situation: Situation | None = None, *,
                        v0: Sequence[float] | None = None) -> dict[str, np.ndarray]:
    """One rollout on a built diagram (reset, set theta/start/situation, simulate).

    Parameters
    ----------
    handle : PointMassDiagram
        From :func:`build_point_mass_diagram`; reused across rollouts.
    theta : array (P,) or None
        Policy parameters (the policy's parameterization); None: ``policy.theta``.
    x0 : array (2,)
        Start of the reference and of the plant (goal-centred frame).
    situation : Situation, optional
        Disturbance scales (default: every configured disturbance on).
    v0 : array (2,), optional
        Initial plant velocity (default 0).

    Returns
    -------
    dict
        ``"x" (n+1, 2)`` measured positions, ``"v" (n+1, 2)`` measured velocities,
        ``"x_ref" (n+1, 2)`` reference, ``"stiffness" (n, n_s)`` applied (clamped)
        stiffness of steps 1..n, ``"actuation" (n, 2)`` the commands u_1..u_n.
    """
    if not isinstance(handle, PointMassDiagram):
        raise TypeError(f"handle must be a PointMassDiagram, got {type(handle).__name__}")
    n = handle.cfg.n_steps
    handle.reset(x0, theta=theta, situation=situation, v0=v0)
    simulator = handle.simulator
    simulator.Initialize()
    simulator.AdvanceTo(n * handle.cfg.dt)
    data = {k: lg.GetLog(handle._log_contexts[k]).data() for k, lg in handle.loggers.items()}
    if data["state"].shape[1] != n + 1:  # pragma: no cover - guards Drake's event timing
        raise RuntimeError(f"expected {n + 1} logged samples, got {data['state'].shape[1]} "
                           f"(dt = {handle.cfg.dt}, n_steps = {n})")
    state = data["state"].T
    return {"x": state[:, :DIMS].copy(), "v": state[:, DIMS:].copy(),
            "x_ref": data["x_ref"].T.copy(), "stiffness": data["stiffness"].T[:n].copy(),
            "actuation": data["actuation"].T[:n].copy()}


# ------------------------------------------------------------------------ backends
class _PointMassBackendBase:
    kind = ""

    def __init__(self, policy: GmrPolicy, cfg: PointMassConfig | None, starts,
                 situations: Sequence[Situation] | None = None) -> None:
        if not isinstance(policy, GmrPolicy):
            raise TypeError(f"policy must be a GmrPolicy, got {type(policy).__name__}")
        cfg = PointMassConfig() if cfg is None else cfg
        if not isinstance(cfg, PointMassConfig):
            raise TypeError(f"cfg must be a PointMassConfig, got {type(cfg).__name__}")
        self.policy = policy
        self.cfg = cfg
        starts = as_float_array("starts", np.atleast_2d(starts), ndim=2, shape=(DIMS,))
        self.starts = starts
        self.x0s, self.situations = expand_situations(starts, situations)
        self.n_situations = len(self.situations)
        self.n_params = policy.n_params
        self.n_stiffness = cfg.stiffness_size(policy, DIMS)
        self.dt = cfg.dt
        self.n_steps = cfg.n_steps

    def worker_spec(self) -> BackendSpec:
        """The picklable spec that rebuilds this backend in a worker."""
        n_sit = self.n_situations // self.starts.shape[0]  # start-major expansion
        return point_mass_spec(self.policy, self.cfg, self.starts, self.situations[:n_sit],
                               kind=self.kind)

    def close(self) -> None:
        pass


class DrakePointMassBackend(_PointMassBackendBase):
    """Rollouts on the Drake diagram (built once, reset per rollout and situation).

    Parameters
    ----------
    policy : GmrPolicy
    cfg : PointMassConfig
    starts : array (n_starts, 2) or (2,)
        Goal-centred start states.
    situations : sequence of Situation, optional
        E.g. ``[Situation("disturbed"), Situation("free", half_plane_scale=0)]``.
        The S axis of the result is every start with every situation, start-major
        (:func:`dsrl_drake.plants.point_mass.expand_situations`).

    ``run(thetas (N, P), seeds=None, situations=None)`` returns a
    :class:`TrajectoryBatch` with ``x (N, S, n+1, 2)`` measured positions (world =
    goal-centred frame), ``velocities`` measured, ``policy_states (N, S, n, 2)`` the
    reference where the policy was evaluated, ``stiffness (N, S, n, n_s)`` applied
    (clamped), ``extras = {"x_ref", "actuation"}``. ``situations`` (N,), optional,
    picks one index into the expanded (start, situation) list per rollout (S = 1).
    A rollout whose theta is non-finite or whose simulation fails (raises, non-finite
    values) is ``failed`` and NaN-filled (:func:`~dsrl_drake.rollouts.runner.run_each`;
    why: :attr:`last_reasons`).
    """

    kind = "drake"

    def __init__(self, policy: GmrPolicy, cfg: PointMassConfig | None, starts,
                 situations: Sequence[Situation] | None = None, *, meshcat: Any = None) -> None:
        super().__init__(policy, cfg, starts, situations)
        self.handle = build_point_mass_diagram(policy, self.cfg, meshcat=meshcat)
        self.last_reasons: dict[int, str] = {}

    def run(self, thetas, seeds=None, situations=None) -> TrajectoryBatch:
        thetas = check_thetas(thetas, self.n_params)
        idx = situation_indices(situations, thetas.shape[0], self.n_situations)
        n, d = self.n_steps, DIMS

        def simulate(r: int, s: int, theta) -> dict:
            k = idx[r, s]
            return simulate_point_mass(self.handle, theta, self.x0s[k], self.situations[k])

        out = run_each(thetas, idx.shape[1], simulate,
                       {"x": (n + 1, d), "v": (n + 1, d), "x_ref": (n + 1, d),
                        "stiffness": (n, self.n_stiffness), "actuation": (n, d)})
        self.last_reasons = out.reasons
        a = out.arrays
        return TrajectoryBatch(x=a["x"], dt=self.dt, policy_states=a["x_ref"][:, :, :-1],
                               stiffness=a["stiffness"], velocities=a["v"],
                               extras={"x_ref": a["x_ref"], "actuation": a["actuation"]},
                               failed=out.failed)


class NumpyPointMassBackend(_PointMassBackendBase):
    """The vectorized numpy twin of :class:`DrakePointMassBackend` (same interface).

    Calls :func:`dsrl_drake.plants.point_mass.simulate_impedance` for all rollouts and
    situations at once (same discrete scheme as the Drake plant; equal to round-off).
    Non-finite thetas are reported ``failed`` (and simulated with zeros); every failed
    rollout is NaN-filled (:func:`~dsrl_drake.rollouts.runner.mark_failed`).
    """

    kind = "numpy"

    def run(self, thetas, seeds=None, situations=None) -> TrajectoryBatch:
        thetas = check_thetas(thetas, self.n_params)
        bad = ~np.all(np.isfinite(thetas), axis=1)
        safe = np.where(bad[:, None], 0.0, thetas)
        if situations is None:
            tb = simulate_impedance(self.policy, safe, self.x0s, self.cfg, self.situations)
        else:
            tb = self._run_picked(safe, situation_indices(situations, thetas.shape[0],
                                                          self.n_situations)[:, 0])
        tb.failed = tb.failed | bad
        return mark_failed(tb)

    def _run_picked(self, thetas: np.ndarray, idx: np.ndarray) -> TrajectoryBatch:
        """Rollout r in situation ``idx[r]`` only (S = 1): one simulation per situation."""
        parts = {int(k): simulate_impedance(self.policy, thetas[idx == k], self.x0s[[k]],
                                            self.cfg, [self.situations[k]])
                 for k in np.unique(idx)}

        def merged(get):
            first = get(next(iter(parts.values())))
            if first is None:
                return None
            arr = np.empty((len(idx),) + first.shape[1:], dtype=first.dtype)
            for k, tb in parts.items():
                arr[idx == k] = get(tb)
            return arr

        ref = next(iter(parts.values()))
        return TrajectoryBatch(
            x=merged(lambda t: t.x), dt=ref.dt, policy_states=merged(lambda t: t.policy_states),
            stiffness=merged(lambda t: t.stiffness), velocities=merged(lambda t: t.velocities),
            extras={k: merged(lambda t, k=k: t.extras[k]) for k in ref.extras},
            failed=merged(lambda t: np.zeros(t.x.shape[0], bool) if t.failed is None
                          else np.asarray(t.failed, bool)))


# ------------------------------------------------------------------------ specs
def build_point_mass_backend(policy: Any, cfg: Any = None, starts: Any = None,
                             situations: Sequence[Any] | None = None, kind: str = "drake"):
    """Factory of the point-mass backends (Rey Sec. 5), for :class:`BackendSpec`.

    Parameters
    ----------
    policy : dict or GmrPolicy
        ``GmrPolicy.to_arrays()`` (what a spec carries) or the policy itself.
    cfg : PointMassConfig, optional
    starts : array (n_starts, 2)
    situations : sequence of Situation, optional
    kind : {"drake", "numpy"}
        :class:`DrakePointMassBackend` or its numpy twin :class:`NumpyPointMassBackend`.
    """
    if starts is None:
        raise ValueError("starts is required")
    cls = DrakePointMassBackend if check_kind(kind) == "drake" else NumpyPointMassBackend
    return cls(as_gmr_policy(policy), cfg, starts, situations)


def point_mass_spec(policy: Any, cfg: Any = None, starts: Any = None,
                    situations: Sequence[Any] | None = None, kind: str = "drake") -> BackendSpec:
    """A :class:`BackendSpec` of the point-mass scenario (same arguments as its backends).

    The policy travels as ``policy.to_arrays()``; ``cfg`` (a frozen
    :class:`~dsrl_drake.plants.point_mass.PointMassConfig`) and the
    :class:`~dsrl_drake.plants.point_mass.Situation` list pickle as they are.
    """
    pol = as_gmr_policy(policy)
    if starts is None:
        raise ValueError("starts is required")
    kw = dict(policy=pol.to_arrays(), cfg=cfg, starts=np.array(starts, dtype=float),
              situations=None if situations is None else list(situations),
              kind=check_kind(kind))
    return BackendSpec(build_point_mass_backend, kw, n_params=pol.n_params,
                       name=f"point_mass[{kind}]")
