"""A DMP with gain schedules driving an arm through variable-gain joint PD (Buchli Sec. 4-5).

Diagram (Buchli Eq. (18)-(22))::

    DmpSystem --q_d, qd_d, K_P--> VariableGainPdController --actuation--> MultibodyPlant
                                         ^ state [q, v]                      |
                                         +-----------------------------------+
    loggers (period dt): plant state, q_d, qd_d, applied (clipped) gains, actuation.

Robots (``JointPdConfig.robot``):

- ``"phantom"``: ``models/phantom_3dof.sdf``, the 3-DOF Phantom-Premium-1.5-shaped arm
  (joints SR, SFE, EB; end effector = frame ``tip``), base welded at the world origin.
- ``"iiwa"``: ``models/iiwa14_primitive.sdf`` (7 joints; end effector = frame
  ``iiwa_flange``, no tool), ``iiwa_link_0`` welded at the world origin.

The plant is discrete with ``time_step = dmp.dt`` (the 500 Hz servo rate of Buchli
Sec. 5.1); the DMP updates at the same instants, so step i applies ``tau_i`` computed
from the DMP outputs of step i and the plant state ``x_i`` (see
:mod:`dsrl_drake.systems.dmp`). Gravity compensation ``T_ff = -tau_g(q)`` comes from a
separate model plant of the same robot (the controller's model). Default damping
multipliers ``xi_i = 2 sqrt(M_ii(q0))`` make each joint critically damped at the start
pose for any gain (``xi sqrt(K) = 2 sqrt(K M_ii)``).

Environment (optional, :class:`JointPdEnvironment`): extra models (e.g. a light
switch, a door) are added to the same plant before ``Finalize`` and extra systems
(e.g. a detent or friction torque driving the plant's applied-generalized-force port)
after it; every output port the environment names is logged at ``dt`` and returned
under its name (``simulate_joint_pd``'s dict, the backend's ``extras``). The robot's
state and actuation use its own model instance, so the plant may hold more bodies and
joints than the robot.

Build once, reset per rollout (:meth:`JointPdDiagram.reset` restores the saved
default Context, then sets theta and the start state). The end-effector positions
are computed after the simulation from the logged ``q`` by forward kinematics on the
plant (same numbers as a logged port, no per-step Python cost).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import Frame, ModelInstanceIndex
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from dsrl_drake.core.checks import as_float_array
from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.policies.dmp import Dmp
from dsrl_drake.rollouts.base import check_thetas
from dsrl_drake.rollouts.runner import run_each, situation_indices
from dsrl_drake.rollouts.spec import BackendSpec
from dsrl_drake.scenarios.models import IIWA_JOINT_NAMES, models_dir
from dsrl_drake.systems.context import sub_contexts
from dsrl_drake.systems.dmp import DmpSystem
from dsrl_drake.systems.variable_gain_pd import VariableGainPdController

__all__ = [
    "ROBOTS",
    "DrakeJointPdBackend",
    "JointPdConfig",
    "JointPdDiagram",
    "JointPdEnvironment",
    "RobotSpec",
    "add_robot",
    "build_joint_pd_backend",
    "build_joint_pd_diagram",
    "critical_xi",
    "make_robot_plant",
    "simulate_joint_pd",
]


@dataclass(frozen=True)
class RobotSpec:
    """Where a robot's model is and which frames matter."""

    model: str
    base: str
    joints: tuple[str, ...]
    ee_frame: str


#: The robots of the joint-PD scenario.
ROBOTS: dict[str, RobotSpec] = {
    "phantom": RobotSpec("phantom_3dof.sdf", "base", ("SR", "SFE", "EB"), "tip"),
    "iiwa": RobotSpec("iiwa14_primitive.sdf", "iiwa_link_0", IIWA_JOINT_NAMES, "iiwa_flange"),
}


class JointPdEnvironment:
    """Hooks for what the plant holds besides the robot (no-ops by default).

    ``add_models(plant)`` runs before ``plant.Finalize()`` (parse/weld further models);
    ``add_systems(builder, plant)`` after it, returning ``{name: OutputPort}`` to log
    (each logged at ``dt``, ``T + 1`` samples, returned as ``(T + 1, size)``). The
    default Context is saved after :meth:`set_default_state` (called on the built
    diagram's root Context), so every rollout starts from the same environment state.
    """

    def add_models(self, plant: MultibodyPlant) -> None:
        pass

    def add_systems(self, builder: DiagramBuilder, plant: MultibodyPlant) -> dict:
        return {}

    def set_default_state(self, diagram: Diagram, plant: MultibodyPlant,
                          root_context: Context) -> None:
        pass


@dataclass
class JointPdConfig:
    """Scenario options (the DMP brings ``dt``, the horizon and the gain bounds).

    Attributes
    ----------
    robot
        ``"phantom"`` or ``"iiwa"``.
    xi
        Damping multipliers (number or one per joint); None: ``2 sqrt(M_ii(q0))``
        (critical damping of each joint at the start pose).
    gravity_compensation
        ``T_ff = -tau_g(q)`` on (Buchli Eq. (20)).
    ee_offset
        End-effector point in the end-effector frame (m).
    model_path
        Alternative model file (same joint and frame names).
    discrete_contact_approximation
        ``MultibodyPlantConfig.discrete_contact_approximation`` ("" = Drake's default;
        matters only with contact, e.g. ``"sap"`` for a switch or a door).
    contact_model
        ``MultibodyPlantConfig.contact_model``.
    """

    robot: Literal["phantom", "iiwa"] = "phantom"
    xi: float | list[float] | None = None
    gravity_compensation: bool = True
    ee_offset: list[float] = dc_field(default_factory=lambda: [0.0, 0.0, 0.0])
    model_path: str | None = None
    discrete_contact_approximation: str = ""
    contact_model: str = "hydroelastic_with_fallback"

    def __post_init__(self):
        if self.robot not in ROBOTS:
            raise ValueError(f"robot must be one of {sorted(ROBOTS)}, got {self.robot!r}")
        if len(self.ee_offset) != 3:
            raise ValueError(f"ee_offset must have 3 entries, got {self.ee_offset}")

    @property
    def spec(self) -> RobotSpec:
        return ROBOTS[self.robot]


def add_robot(plant: MultibodyPlant, cfg: JointPdConfig) -> ModelInstanceIndex:
    """Parse the robot of ``cfg`` into ``plant`` and weld its base to the world."""
    spec = cfg.spec
    path = Path(cfg.model_path) if cfg.model_path is not None else models_dir() / spec.model
    if not path.is_file():
        raise FileNotFoundError(f"robot model not found: {path}")
    (instance,) = Parser(plant).AddModels(str(path))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(spec.base, instance))
    return instance


def _check_joints(plant: MultibodyPlant, cfg: JointPdConfig,
                  instance: ModelInstanceIndex | None = None) -> None:
    spec = cfg.spec
    n = len(spec.joints)
    if instance is None:
        instance = plant.GetModelInstanceByName(plant.GetModelInstanceName(
            plant.GetBodyByName(spec.base).model_instance()))
    nq, nv = plant.num_positions(instance), plant.num_velocities(instance)
    if nq != n or nv != n:
        raise ValueError(f"{cfg.robot}: expected {n} positions/velocities, got {nq}/{nv}")
    # the instance's coordinates, in the instance's order, must be the joints in order
    q_idx = plant.GetPositionsFromArray(instance, np.arange(plant.num_positions(), dtype=float))
    v_idx = plant.GetVelocitiesFromArray(instance,
                                         np.arange(plant.num_velocities(), dtype=float))
    for i, name in enumerate(spec.joints):
        j = plant.GetJointByName(name, instance)
        if j.position_start() != int(q_idx[i]) or j.velocity_start() != int(v_idx[i]):
            raise ValueError(f"{cfg.robot}: joint {name!r} must be coordinate {i}")


def _robot_actuation_matrix(plant: MultibodyPlant, instance: ModelInstanceIndex
                            ) -> np.ndarray:
    """``B`` restricted to the robot's velocities (rows) and its actuation-port order."""
    B = plant.MakeActuationMatrix()
    v_idx = plant.GetVelocitiesFromArray(
        instance, np.arange(plant.num_velocities(), dtype=float)).astype(int)
    u_idx = [plant.get_joint_actuator(a).input_start()
             for a in plant.GetJointActuatorIndices(instance)]
    return B[np.ix_(v_idx, sorted(u_idx))]


def make_robot_plant(cfg: JointPdConfig | str = "phantom", time_step: float = 0.0
                     ) -> MultibodyPlant:
    """A finalized stand-alone plant of the robot (model evaluation: FK, M, gravity)."""
    cfg = JointPdConfig(robot=cfg) if isinstance(cfg, str) else cfg
    plant = MultibodyPlant(time_step)
    instance = add_robot(plant, cfg)
    plant.Finalize()
    _check_joints(plant, cfg, instance)
    return plant


def critical_xi(plant: MultibodyPlant, q) -> np.ndarray:
    """``xi_i = 2 sqrt(M_ii(q))``: critical damping of each joint alone at ``q``."""
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, as_float_array("q", q, ndim=1, shape=(plant.num_positions(),)))
    return 2.0 * np.sqrt(np.diag(plant.CalcMassMatrix(ctx)))


@dataclass
class JointPdDiagram:
    """A built joint-PD diagram and what a rollout needs to reuse it."""

    diagram: Diagram
    plant: MultibodyPlant
    model_plant: MultibodyPlant
    instance: ModelInstanceIndex
    dmp_system: DmpSystem
    controller: VariableGainPdController
    loggers: dict[str, VectorLogSink]
    simulator: Simulator
    context: Context
    default_context: Context
    dmp: Dmp
    cfg: JointPdConfig
    ee_frame: Frame
    xi: np.ndarray
    environment: JointPdEnvironment | None = None
    env_signals: tuple[str, ...] = ()
    _sub: dict[str, Context] = dc_field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._sub = sub_contexts(self.context, {
            "dmp": self.dmp_system, "plant": self.plant, "controller": self.controller})
        self._log_contexts = sub_contexts(self.context, self.loggers)
        self._fk_context = self.plant.CreateDefaultContext()
        self._ee_offset = np.asarray(self.cfg.ee_offset, dtype=float).reshape(3, 1)

    @property
    def n_dofs(self) -> int:
        return self.dmp.n_dofs

    @property
    def plant_context(self) -> Context:
        return self._sub["plant"]

    @property
    def controller_context(self) -> Context:
        return self._sub["controller"]

    def reset(self, theta: Sequence[float] | None = None, q0: Sequence[float] | None = None,
              v0: Sequence[float] | None = None) -> None:
        """Restore the default Context, then set theta and the start (default: the
        DMP's ``q0`` at rest, the DMP and the plant alike). Logs are cleared."""
        n = self.n_dofs
        q0 = self.dmp.q0 if q0 is None else as_float_array("q0", q0, ndim=1, shape=(n,))
        v0 = np.zeros(n) if v0 is None else as_float_array("v0", v0, ndim=1, shape=(n,))
        self.context.SetTimeStateAndParametersFrom(self.default_context)
        if theta is not None:
            self.dmp_system.set_theta(self._sub["dmp"], theta)
        self.dmp_system.set_initial_state(self._sub["dmp"], q0)
        self.plant.SetPositionsAndVelocities(self._sub["plant"], self.instance,
                                             np.concatenate([q0, v0]))
        for k, logger in self.loggers.items():
            logger.GetMutableLog(self._log_contexts[k]).Clear()

    def ee_positions(self, q) -> np.ndarray:
        """End-effector positions ``(..., 3)`` in world for joint positions ``(..., n)``."""
        q = np.asarray(q, dtype=float)
        flat = q.reshape(-1, self.n_dofs)
        out = np.empty((flat.shape[0], 3))
        ctx, plant, world = self._fk_context, self.plant, self.plant.world_frame()
        for i, qi in enumerate(flat):
            plant.SetPositions(ctx, self.instance, qi)
            out[i] = plant.CalcPointsPositions(ctx, self.ee_frame, self._ee_offset, world)[:, 0]
        return out.reshape(q.shape[:-1] + (3,))


def build_joint_pd_diagram(dmp: Dmp, cfg: JointPdConfig | None = None, *,
                           meshcat: Any = None,
                           environment: JointPdEnvironment | None = None) -> JointPdDiagram:
    """Build DMP + variable-gain PD + arm, once.

    Parameters
    ----------
    dmp : Dmp
        ``n_dofs`` must match the robot; its ``dt`` is the plant's time step, its
        ``k_min``/``k_max`` the controller's default gain bounds.
    cfg : JointPdConfig, optional
    meshcat : pydrake.geometry.Meshcat, optional
        Adds default visualization (slower).
    environment : JointPdEnvironment, optional
        Extra models and systems (and logged signals) besides the robot.
    """
    cfg = JointPdConfig() if cfg is None else cfg
    if not isinstance(cfg, JointPdConfig):
        raise TypeError(f"cfg must be a JointPdConfig, got {type(cfg).__name__}")
    if not isinstance(dmp, Dmp):
        raise TypeError(f"dmp must be a Dmp, got {type(dmp).__name__}")
    spec = cfg.spec
    n = len(spec.joints)
    if dmp.n_dofs != n:
        raise ValueError(f"robot {cfg.robot!r} has {n} joints, the DMP {dmp.n_dofs} DOFs")
    builder = DiagramBuilder()
    pcfg = MultibodyPlantConfig(time_step=dmp.dt, contact_model=cfg.contact_model)
    if cfg.discrete_contact_approximation:
        pcfg.discrete_contact_approximation = cfg.discrete_contact_approximation
    plant, _ = AddMultibodyPlant(pcfg, builder)
    instance = add_robot(plant, cfg)
    if environment is not None:
        environment.add_models(plant)
    plant.Finalize()
    _check_joints(plant, cfg, instance)
    if plant.num_actuated_dofs(instance) != n or not np.array_equal(
            _robot_actuation_matrix(plant, instance), np.eye(n)):
        raise ValueError(f"{cfg.robot}: actuators must drive the joints in order")
    model_plant = make_robot_plant(cfg)
    xi = critical_xi(model_plant, dmp.q0) if cfg.xi is None else np.broadcast_to(
        np.asarray(cfg.xi, dtype=float), (n,)).copy()
    dmp_system = builder.AddNamedSystem("dmp", DmpSystem(dmp))
    controller = builder.AddNamedSystem("controller", VariableGainPdController(
        model_plant, xi=xi, k_min=dmp.k_min, k_max=dmp.k_max,
        gravity_compensation=cfg.gravity_compensation))
    state = plant.get_state_output_port(instance)
    builder.Connect(dmp_system.get_q_d_output_port(), controller.get_q_d_input_port())
    builder.Connect(dmp_system.get_qd_d_output_port(), controller.get_qd_d_input_port())
    builder.Connect(dmp_system.get_gains_output_port(), controller.get_gains_input_port())
    builder.Connect(state, controller.get_state_input_port())
    builder.Connect(controller.get_actuation_output_port(),
                    plant.get_actuation_input_port(instance))
    dt = dmp.dt
    loggers = {
        "state": LogVectorOutput(state, builder, dt),
        "q_d": LogVectorOutput(dmp_system.get_q_d_output_port(), builder, dt),
        "qd_d": LogVectorOutput(dmp_system.get_qd_d_output_port(), builder, dt),
        "gains": LogVectorOutput(controller.get_applied_gains_output_port(), builder, dt),
        "actuation": LogVectorOutput(controller.get_actuation_output_port(), builder, dt),
    }
    env_ports = {} if environment is None else dict(environment.add_systems(builder, plant))
    for name, port in env_ports.items():
        if name in loggers:
            raise ValueError(f"environment signal name {name!r} is taken")
        loggers[name] = LogVectorOutput(port, builder, dt)
    for name, logger in loggers.items():
        logger.set_name(f"{name}_logger")
    if meshcat is not None:
        from pydrake.visualization import AddDefaultVisualization

        AddDefaultVisualization(builder, meshcat)
    diagram = builder.Build()
    diagram.set_name(f"joint_pd_{cfg.robot}")
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), instance, dmp.q0)
    if environment is not None:
        environment.set_default_state(diagram, plant, context)
    return JointPdDiagram(
        diagram=diagram, plant=plant, model_plant=model_plant, instance=instance,
        dmp_system=dmp_system, controller=controller, loggers=loggers, simulator=simulator,
        context=context, default_context=context.Clone(), dmp=dmp, cfg=cfg,
        ee_frame=plant.GetFrameByName(spec.ee_frame, instance), xi=xi,
        environment=environment, env_signals=tuple(env_ports))


def simulate_joint_pd(handle: JointPdDiagram, theta: Sequence[float] | None = None, *,
                      q0: Sequence[float] | None = None) -> dict[str, np.ndarray]:
    """One rollout on a built diagram (reset, set theta, simulate ``dmp.duration``).

    Returns
    -------
    dict
        ``"q", "qd" (T+1, n)`` measured, ``"q_d", "qd_d" (T+1, n)`` the DMP reference,
        ``"gains" (T, n)`` applied (clipped) gains of steps 0..T-1, ``"tau" (T, n)``
        actuation of steps 0..T-1, ``"ee" (T+1, 3)`` end-effector positions (m).
    """
    if not isinstance(handle, JointPdDiagram):
        raise TypeError(f"handle must be a JointPdDiagram, got {type(handle).__name__}")
    T, n = handle.dmp.n_steps, handle.n_dofs
    handle.reset(theta, q0)
    sim = handle.simulator
    sim.Initialize()
    sim.AdvanceTo(T * handle.dmp.dt)
    data = {k: lg.GetLog(handle._log_contexts[k]).data() for k, lg in handle.loggers.items()}
    if data["state"].shape[1] != T + 1:  # pragma: no cover - guards Drake's event timing
        raise RuntimeError(f"expected {T + 1} logged samples, got {data['state'].shape[1]}")
    state = data["state"].T
    q = state[:, :n].copy()
    out = {"q": q, "qd": state[:, n:].copy(), "q_d": data["q_d"].T.copy(),
           "qd_d": data["qd_d"].T.copy(), "gains": data["gains"].T[:T].copy(),
           "tau": data["actuation"].T[:T].copy(), "ee": handle.ee_positions(q)}
    for k in handle.env_signals:
        out[k] = data[k].T.copy()
    return out


class DrakeJointPdBackend:
    """Rollouts on the Drake joint-PD diagram (built once, reset per rollout).

    ``run(thetas (N, P), seeds=None, situations=None)`` returns a :class:`TrajectoryBatch`
    with ``x (N, 1, T+1, n)`` the measured joint positions, ``velocities`` measured,
    ``stiffness (N, 1, T, n)`` the applied gains, ``policy_states (N, 1, T, 1)`` the DMP
    phases (the learner's states) and ``extras = {"ee", "q_d", "qd_d", "tau"}`` (+ the
    environment's signals). One situation (``situations`` may only pick index 0). A
    rollout whose theta is non-finite or whose simulation fails (raises, non-finite
    values) is ``failed`` and NaN-filled (:func:`~dsrl_drake.rollouts.runner.run_each`;
    why: :attr:`last_reasons`); its phases stay. Deterministic (``seeds`` are ignored).
    """

    def __init__(self, dmp: Dmp, cfg: JointPdConfig | None = None, *, meshcat: Any = None,
                 environment: JointPdEnvironment | None = None):
        self.handle = build_joint_pd_diagram(dmp, cfg, meshcat=meshcat,
                                             environment=environment)
        self.environment = environment
        self.last_reasons: dict[int, str] = {}
        self.dmp = dmp
        self.cfg = self.handle.cfg
        self.n_params = dmp.n_params
        self.dt = dmp.dt
        self.n_steps = dmp.n_steps

    def run(self, thetas, seeds=None, situations=None) -> TrajectoryBatch:
        thetas = check_thetas(thetas, self.n_params)
        N, T, n = thetas.shape[0], self.n_steps, self.dmp.n_dofs
        situation_indices(situations, N, 1)  # one situation: validates only
        keys = {"q": (T + 1, n), "qd": (T + 1, n), "q_d": (T + 1, n), "qd_d": (T + 1, n),
                "gains": (T, n), "tau": (T, n), "ee": (T + 1, 3)}
        h = self.handle
        for k in h.env_signals:
            keys[k] = (T + 1, h.loggers[k].get_input_port().size())
        res = run_each(thetas, 1, lambda r, s, theta: simulate_joint_pd(h, theta), keys)
        self.last_reasons = res.reasons
        out = res.arrays
        states = np.broadcast_to(self.dmp.learner_states(), (N, 1, T, 1)).copy()
        return TrajectoryBatch(x=out["q"], dt=self.dt, policy_states=states,
                               stiffness=out["gains"], velocities=out["qd"],
                               extras={"ee": out["ee"], "q_d": out["q_d"],
                                       "qd_d": out["qd_d"], "tau": out["tau"],
                                       **{k: out[k] for k in h.env_signals}},
                               failed=res.failed)

    def worker_spec(self) -> BackendSpec:
        """The picklable spec that rebuilds this backend in a worker (no Meshcat)."""
        return BackendSpec(build_joint_pd_backend,
                           dict(dmp=self.dmp, cfg=self.cfg, environment=self.environment),
                           n_params=self.n_params, name=f"joint_pd[{self.cfg.robot}]")

    def close(self) -> None:
        pass


def build_joint_pd_backend(dmp: Dmp, cfg: JointPdConfig | None = None,
                           environment: JointPdEnvironment | None = None) -> DrakeJointPdBackend:
    """Factory of :class:`DrakeJointPdBackend` (for :class:`BackendSpec`: plain, picklable data)."""
    return DrakeJointPdBackend(dmp, cfg, environment=environment)
