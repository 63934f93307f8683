"""The iiwa in task space for the side-by-side comparison, as a Drake Diagram.

Diagram::

    ReferenceSource --x_ref, v_ref, stiffness--> CartesianImpedanceController --> iiwa plant
         ^ task_state (measured)                  ^ phi_ref = 0, omega_ref = 0      |
         +----------------------------------------+---------- state ----------------+

- plant: ``models/iiwa14_primitive.sdf`` (no tool), discrete at ``dt``; the controlled
  point is the flange origin (frame ``iiwa_flange``), its task plane the world x-z plane
  (``x1`` = world x, ``x2`` = world z) at the start's y, the pitch held at the start
  orientation (``R0`` = the flange orientation at the start, so ``phi_ref = 0``).
- :class:`~dsrl_drake.systems.cartesian_impedance.CartesianImpedanceController` on a
  model plant of the same arm (gravity compensated exactly), modal damping, frequencies
  capped for the sampled loop (``time_step = dt``).
- :class:`~dsrl_drake.systems.reference_source.ReferenceSource`: a thin adapter over a
  reference family of
  :mod:`dsrl_drake.plants.comparison` (DMP or GMR, open or closed loop); theta and the goal
  schedule are numeric parameters, the family's state (the GMR reference) discrete
  state updated every ``dt``.

Perturbations (:class:`~dsrl_drake.plants.comparison.Perturbation`): the push is a world-frame
force on the flange origin (the plant's applied-spatial-force input, fixed per
simulation segment); the hold locks all seven joints during its window (Drake joint
locking: zero velocity, pose kept); the goal shift is the reference family's goal
schedule. The simulation advances segment by segment between the window edges, so a
step whose start time is inside a window is perturbed, as in the numpy point mass.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydrake.common.value import Value
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    ExternallyAppliedSpatialForce,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from dsrl_drake.core.checks import check_int, check_positive
from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.plants.cartesian import planar_pose
from dsrl_drake.plants.comparison import Perturbation
from dsrl_drake.rollouts.base import check_thetas
from dsrl_drake.rollouts.runner import run_each
from dsrl_drake.scenarios.joint_pd import JointPdConfig, add_robot, make_robot_plant
from dsrl_drake.scenarios.models import NOMINAL_Q
from dsrl_drake.systems.cartesian_impedance import CartesianImpedanceController
from dsrl_drake.systems.reference_source import ReferenceSource

__all__ = ["DrakeIiwaTaskBackend", "IiwaTaskSpec", "ReferenceSource", "build_iiwa_task_diagram",
           "planar_ik", "simulate_iiwa_task"]

EE_FRAME = "iiwa_flange"


@dataclass
class IiwaTaskSpec:
    """The iiwa task-space scenario (SI units).

    Attributes
    ----------
    start : [x1, x2]
        World x and z of the flange at the start (at rest; solved by :func:`planar_ik`
        with the arm in the x-z plane and the flange orientation of ``q_guess``).
    dt, n_steps
        Plant / controller / reference step (s) and episode length.
    s_min, s_max
        Bounds of the applied stiffness (N/m).
    gains
        Overrides of :class:`~dsrl_drake.plants.cartesian.CartesianImpedanceGains` fields.
    q_guess
        Joint positions seeding the IK (default: :data:`dsrl_drake.scenarios.models.NOMINAL_Q`,
        flange pointing down).
    """

    start: list[float]
    dt: float = 0.01
    n_steps: int = 350
    s_min: float = 50.0
    s_max: float = 2000.0
    gains: dict = field(default_factory=dict)
    q_guess: list[float] | None = None

    def __post_init__(self):
        if len(self.start) != 2:
            raise ValueError(f"start must be [x1, x2] (world x, z), got {self.start}")
        self.dt = check_positive("dt", self.dt)
        self.n_steps = check_int("n_steps", self.n_steps, minimum=1)
        if not 0 < self.s_min <= self.s_max:
            raise ValueError(f"need 0 < s_min <= s_max, got {self.s_min}, {self.s_max}")


def planar_ik(plant: MultibodyPlant, frame, target_xz, R_target, q_guess) -> np.ndarray:
    """Joint positions putting ``frame`` at world ``(x, y0, z)`` with orientation
    ``R_target``, moving only joints 2, 4, 6 from ``q_guess`` (joints 1, 3, 5, 7 keep
    their values: with zeros the arm stays in the x-z plane). ``ValueError`` if the
    residual exceeds 1e-6."""
    from scipy.optimize import least_squares

    ctx = plant.CreateDefaultContext()
    q = np.array(q_guess, dtype=float)
    idx = [1, 3, 5]

    def resid(z):
        q[idx] = z
        plant.SetPositions(ctx, q)
        X = frame.CalcPoseInWorld(ctx)
        xi = planar_pose(X.translation(), X.rotation().matrix(), R_target)
        return np.array([xi[0] - target_xz[0], xi[1] - target_xz[1], xi[2]])

    sol = least_squares(resid, q[idx], xtol=1e-14, ftol=1e-14, gtol=1e-14)
    q[idx] = sol.x
    res = resid(sol.x)
    if np.max(np.abs(res)) > 1e-6:
        raise ValueError(f"planar IK failed for flange target {list(target_xz)} (residual "
                         f"{res}); choose a reachable start")
    return q.copy()


@dataclass
class IiwaTaskDiagram:
    diagram: Any
    plant: MultibodyPlant
    source: ReferenceSource
    controller: CartesianImpedanceController
    simulator: Simulator
    context: Context
    default_context: Context
    loggers: dict
    q0: np.ndarray
    spec: IiwaTaskSpec
    family: Any
    flange_body_index: Any
    p_BF: np.ndarray


def build_iiwa_task_diagram(family: Any, spec: IiwaTaskSpec) -> IiwaTaskDiagram:
    """Build reference family + Cartesian impedance + iiwa once (reset per rollout)."""
    if not isinstance(spec, IiwaTaskSpec):
        raise TypeError(f"spec must be an IiwaTaskSpec, got {type(spec).__name__}")
    if family.dims != 2:
        raise ValueError(f"the iiwa task plane is 2-D, the family has {family.dims} axes")
    if abs(family.dt - spec.dt) > 1e-12:
        raise ValueError(f"the family's dt {family.dt} differs from the scenario's {spec.dt}")
    rcfg = JointPdConfig(robot="iiwa")
    model = make_robot_plant(rcfg)
    flange = model.GetFrameByName(EE_FRAME)
    ctx = model.CreateDefaultContext()
    q_guess = np.asarray(NOMINAL_Q if spec.q_guess is None else spec.q_guess, dtype=float)
    model.SetPositions(ctx, q_guess)
    R0 = flange.CalcPoseInWorld(ctx).rotation().matrix()
    q0 = planar_ik(model, flange, spec.start, R0, q_guess)
    model.SetPositions(ctx, q0)
    y0 = float(flange.CalcPoseInWorld(ctx).translation()[1])
    gains = {"s_min": spec.s_min, "s_max": spec.s_max, "y_plane": y0, **spec.gains}

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=spec.dt), builder)
    instance = add_robot(plant, rcfg)
    plant.Finalize()
    ctrl = builder.AddNamedSystem("controller", CartesianImpedanceController(
        model, flange, gains=gains, q_nominal=q0, R0=R0, time_step=spec.dt))
    src = builder.AddNamedSystem("reference", ReferenceSource(family, spec.n_steps))
    builder.Connect(plant.get_state_output_port(instance), ctrl.get_state_input_port())
    builder.Connect(ctrl.get_actuation_output_port(), plant.get_actuation_input_port(instance))
    builder.Connect(ctrl.get_task_state_output_port(), src.get_input_port(0))
    for name in ("x_ref", "v_ref", "stiffness"):
        builder.Connect(src.GetOutputPort(name), ctrl.get_reference_input_port(name))
    for name, size in (("phi_ref", 1), ("omega_ref", 1)):
        zero = builder.AddNamedSystem(f"{name}_zero", ConstantVectorSource(np.zeros(size)))
        builder.Connect(zero.get_output_port(), ctrl.get_reference_input_port(name))
    dt = spec.dt
    loggers = {"task_state": LogVectorOutput(ctrl.get_task_state_output_port(), builder, dt),
               "x_ref": LogVectorOutput(src.GetOutputPort("x_ref"), builder, dt),
               "stiffness": LogVectorOutput(ctrl.GetOutputPort("applied_stiffness"),
                                            builder, dt)}
    diagram = builder.Build()
    sim = Simulator(diagram)
    context = sim.get_mutable_context()
    pctx = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(pctx, q0)
    fl = plant.GetFrameByName(EE_FRAME)
    return IiwaTaskDiagram(diagram, plant, src, ctrl, sim, context, context.Clone(), loggers,
                           q0, spec, family, fl.body().index(),
                           fl.GetFixedPoseInBodyFrame().translation().copy())


def _push_value(h: IiwaTaskDiagram, force_xz) -> Value:
    """A one-element force list (a zero force when off, so the port keeps its type)."""
    if force_xz is None:
        force_xz = (0.0, 0.0)
    f = ExternallyAppliedSpatialForce()
    f.body_index = h.flange_body_index
    f.p_BoBq_B = h.p_BF
    f.F_Bq_W = SpatialForce(np.zeros(3), np.array([force_xz[0], 0.0, force_xz[1]]))
    return Value[list[ExternallyAppliedSpatialForce]]([f])


def simulate_iiwa_task(h: IiwaTaskDiagram, theta, perturbation: Perturbation | None = None
                       ) -> dict[str, np.ndarray]:
    """One rollout: reset, set theta and the goal schedule, simulate segment by segment.

    Returns ``x, v (T+1, 2)`` measured flange ``[x, z]`` and rates, ``x_ref (T+1, 2)``,
    ``stiffness (T, 1)`` applied, ``phi (T+1,)`` the pitch error, ``goal_offsets``.
    """
    pert = Perturbation() if perturbation is None else perturbation
    spec, T, dt = h.spec, h.spec.n_steps, h.spec.dt
    pert.check(2, dt, T)
    ctx = h.context
    ctx.SetTimeStateAndParametersFrom(h.default_context)
    src_ctx = h.source.GetMyMutableContextFromRoot(ctx)
    h.source.set_theta(src_ctx, theta)
    offsets = pert.goal_offsets(2, dt, T)
    h.source.set_goal_offsets(src_ctx, offsets)
    h.source.set_initial_state(src_ctx, spec.start)
    pctx = h.plant.GetMyMutableContextFromRoot(ctx)
    port = h.plant.get_applied_spatial_force_input_port()
    port.FixValue(pctx, _push_value(h, None))
    for lg in h.loggers.values():
        lg.GetMutableLog(lg.GetMyMutableContextFromRoot(ctx)).Clear()
    # window edges (snapped to the step grid): (time, action)
    events = []
    if pert.push is not None:
        on = round(pert.push.onset / dt)
        off = min(round((pert.push.onset + pert.push.duration) / dt), T)
        events += [(on, "push_on"), (off, "push_off")]
    if pert.hold is not None:
        on = round(pert.hold.onset / dt)
        off = min(round((pert.hold.onset + pert.hold.duration) / dt), T)
        events += [(on, "hold_on"), (off, "hold_off")]
    joints = [h.plant.get_joint(j) for j in h.plant.GetJointIndices()
              if h.plant.get_joint(j).num_velocities() > 0]
    sim = h.simulator
    sim.Initialize()
    for k, action in sorted(events):
        if k < T:
            sim.AdvanceTo(k * dt)
        if action == "push_on":
            port.FixValue(pctx, _push_value(h, pert.push.force))
        elif action == "push_off":
            port.FixValue(pctx, _push_value(h, None))
        elif action == "hold_on":
            for j in joints:
                j.Lock(pctx)
        else:
            for j in joints:
                j.Unlock(pctx)
    sim.AdvanceTo(T * dt)
    data = {k: lg.GetLog(lg.GetMyContextFromRoot(ctx)).data().T.copy()
            for k, lg in h.loggers.items()}
    ts = data["task_state"]
    if ts.shape[0] != T + 1:  # pragma: no cover - guards Drake's event timing
        raise RuntimeError(f"expected {T + 1} logged samples, got {ts.shape[0]}")
    return {"x": ts[:, :2], "v": ts[:, 3:5], "phi": ts[:, 2], "x_ref": data["x_ref"],
            "stiffness": data["stiffness"][:T], "goal_offsets": offsets}


class DrakeIiwaTaskBackend:
    """Rollouts of a reference family on the Drake iiwa (same layout as
    :func:`dsrl_drake.plants.comparison.simulate_point_mass`).

    ``run(thetas, seeds=None, situations=None)``: ``situations`` is the
    :class:`~dsrl_drake.plants.comparison.Perturbation` every rollout of the batch runs
    under (default: none; the goal schedule, ``extras["goal"]``, is the batch's). A
    rollout whose theta is not finite or whose simulation fails (raises, non-finite
    values) is ``failed`` and NaN-filled (:func:`~dsrl_drake.rollouts.runner.run_each`;
    why: :attr:`last_reasons`). Deterministic (``seeds`` are ignored). No
    ``worker_spec``: ``extras["goal"]`` has no rollout axis, so its batches cannot be
    reassembled by the parallel backends.
    """

    def __init__(self, family: Any, spec: IiwaTaskSpec) -> None:
        self.family = family
        self.spec = spec
        self.handle = build_iiwa_task_diagram(family, spec)
        self.n_params = family.n_params
        self.dt = spec.dt
        self.n_steps = spec.n_steps
        self.last_reasons: dict[int, str] = {}

    def run(self, thetas, seeds=None, situations: Perturbation | None = None
            ) -> TrajectoryBatch:
        th = check_thetas(thetas, self.n_params)
        T = self.n_steps
        pert = Perturbation() if situations is None else situations
        if not isinstance(pert, Perturbation):
            raise TypeError(f"situations must be a Perturbation (one per batch), got "
                            f"{type(pert).__name__}")
        pert.check(2, self.dt, T)  # a bad perturbation is an input error, not a failed rollout
        offsets = pert.goal_offsets(2, self.dt, T)
        res = run_each(th, 1, lambda r, s, theta: simulate_iiwa_task(self.handle, theta, pert),
                       {"x": (T + 1, 2), "v": (T + 1, 2), "x_ref": (T + 1, 2),
                        "stiffness": (T, 1)})
        self.last_reasons = res.reasons
        a = res.arrays
        ls = self.family.learner_states(np.nan_to_num(a["x_ref"][:, 0]), offsets)
        return TrajectoryBatch(x=a["x"], dt=self.dt, policy_states=ls[:, None],
                               stiffness=a["stiffness"], velocities=a["v"],
                               extras={"x_ref": a["x_ref"], "goal": self.family.goal + offsets},
                               failed=res.failed)

    def close(self) -> None:
        pass

