"""CartesianImpedanceController (Rey Sec. 6) and its numpy core ``dsrl_drake.plants.cartesian``."""

import numpy as np
import pytest
import scipy.linalg
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
from scipy.spatial.transform import Rotation

from dsrl_drake.plants import cartesian as C
from dsrl_drake.scenarios.models import NOMINAL_Q, load_iiwa_shovel, make_control_plant
from dsrl_drake.systems.cartesian_impedance import OMEGA_DT_MAX, CartesianImpedanceController

DT = 0.002  # plant time step of the closed-loop tests (s)


@pytest.fixture(scope="module")
def control_plant():
    return make_control_plant()


@pytest.fixture
def controller(control_plant):
    plant, h = control_plant
    return CartesianImpedanceController(plant, h.tool_frame, q_nominal=NOMINAL_Q)


def _model(plant, frame, q, v):
    ctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(ctx, np.r_[q, v])
    X = frame.CalcPoseInWorld(ctx)
    J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, frame, np.zeros(3),
                                          plant.world_frame(), plant.world_frame())
    return dict(J=J, M=plant.CalcMassMatrix(ctx), g=plant.CalcGravityGeneralizedForces(ctx),
                p=X.translation(), R=X.rotation().matrix())


def _nominal_xi(plant, frame):
    m = _model(plant, frame, NOMINAL_Q, np.zeros(7))
    return C.planar_pose(m["p"], m["R"])


def _fix_inputs(ctrl, ctx, x_ref, phi_ref, v_ref, omega_ref, s, q, v):
    ctrl.get_reference_input_port("x_ref").FixValue(ctx, np.asarray(x_ref, float))
    ctrl.get_reference_input_port("phi_ref").FixValue(ctx, [phi_ref])
    ctrl.get_reference_input_port("v_ref").FixValue(ctx, np.asarray(v_ref, float))
    ctrl.get_reference_input_port("omega_ref").FixValue(ctx, [omega_ref])
    ctrl.get_reference_input_port("stiffness").FixValue(ctx, [s])
    ctrl.get_state_input_port().FixValue(ctx, np.r_[q, v])


# ----------------------------------------------------------------- ports
def test_port_names_and_sizes(controller):
    inputs = {controller.get_input_port(i).get_name(): controller.get_input_port(i).size()
              for i in range(controller.num_input_ports())}
    outputs = {controller.get_output_port(i).get_name(): controller.get_output_port(i).size()
               for i in range(controller.num_output_ports())}
    assert inputs == {"x_ref": 2, "phi_ref": 1, "v_ref": 2, "omega_ref": 1, "stiffness": 1,
                      "state": 14}
    assert outputs == {"actuation": 7, "task_state": 6, "applied_stiffness": 1}
    # Narrow dependencies: task_state only from the state; actuation from everything.
    out = {controller.get_output_port(i).get_name(): i
           for i in range(controller.num_output_ports())}
    for name in inputs:
        j = controller.GetInputPort(name).get_index()
        assert controller.HasDirectFeedthrough(j, out["actuation"])
        assert controller.HasDirectFeedthrough(j, out["task_state"]) == (name == "state")
    assert controller.num_continuous_states() == 0
    assert controller.num_discrete_state_groups() == 0


# ------------------------------------------------------- hand computation
def _hand_torque(m, q, v, x_ref, phi_ref, v_ref, omega_ref, s, gains, q_nom, limits, mode):
    """Rey Sec. 6 law written out directly (scipy rotations and matrix functions)."""
    P = np.zeros((6, 6))  # [x1, x2, phi, y, roll, yaw] <- [wx, wy, wz, vx, vy, vz]
    P[0, 3] = P[1, 5] = P[3, 4] = P[4, 0] = P[5, 2] = 1.0
    P[2, 1] = -1.0
    Jt = P @ m["J"]
    Minv = np.linalg.inv(m["M"])
    Lam = np.linalg.inv(Jt @ Minv @ Jt.T)
    s_app = min(max(s, gains.s_min), gains.s_max)
    K = np.diag([s_app, s_app, gains.orientation_scale * s_app, gains.k_out_translation,
                 gains.k_out_rotation, gains.k_out_rotation])
    if mode == "double_diagonalization":
        L = np.linalg.cholesky(Lam)
        Li = np.linalg.inv(L)
        D = 2 * gains.damping_ratio * L @ np.real(scipy.linalg.sqrtm(Li @ K @ Li.T)) @ L.T
    else:
        D = np.diag(2 * gains.damping_ratio * np.sqrt(np.diag(K) * np.diag(Lam)))
    R_ref = Rotation.from_euler("y", -phi_ref).as_matrix()
    r = Rotation.from_matrix(R_ref @ m["R"].T).as_rotvec()
    e = np.array([x_ref[0] - m["p"][0], x_ref[1] - m["p"][2], -r[1], gains.y_plane - m["p"][1],
                  r[0], r[2]])
    e_dot = np.r_[v_ref, omega_ref, 0, 0, 0] - Jt @ v
    N_T = np.eye(7) - Jt.T @ Lam @ Jt @ Minv
    tau = (Jt.T @ (K @ e + D @ e_dot)
           + N_T @ (gains.k_null * (q_nom - q) - gains.d_null * v) - m["g"])
    return np.clip(tau, -limits, limits), tau


@pytest.mark.parametrize("mode", ["double_diagonalization", "diagonal"])
def test_torques_match_hand_computation(control_plant, mode):
    plant, h = control_plant
    rng = np.random.default_rng(7)
    q = NOMINAL_Q + rng.uniform(-0.03, 0.03, 7)
    v = rng.uniform(-0.1, 0.1, 7)
    gains = C.CartesianImpedanceGains(damping_ratio=0.8, k_null=5.0)
    q_nom = NOMINAL_Q + 0.05
    m = _model(plant, h.tool_frame, q, v)
    xi = C.planar_pose(m["p"], m["R"])  # reference a little off the actual pose
    x_ref, phi_ref, v_ref, omega_ref, s = xi[:2] + [0.01, -0.005], xi[2] + 0.002, [0.05, -0.02], \
        0.05, 200.0
    ctrl = CartesianImpedanceController(plant, h.tool_frame, gains=gains, q_nominal=q_nom,
                                        damping_mode=mode)
    ctx = ctrl.CreateDefaultContext()
    _fix_inputs(ctrl, ctx, x_ref, phi_ref, v_ref, omega_ref, s, q, v)
    tau = ctrl.get_actuation_output_port().Eval(ctx)
    limits = plant.GetEffortUpperLimits()
    expected, raw = _hand_torque(m, q, v, x_ref, phi_ref, v_ref, omega_ref, s, gains, q_nom,
                                 limits, mode)
    assert np.all(np.abs(raw) < limits)  # the comparison is not hidden by clipping
    np.testing.assert_allclose(tau, expected, rtol=1e-7, atol=1e-7)
    # task_state = [x1, x2, phi, rates]
    xs = ctrl.get_task_state_output_port().Eval(ctx)
    phi = np.arctan2(m["R"][2, 0], m["R"][0, 0])
    V = m["J"] @ v
    np.testing.assert_allclose(xs, [m["p"][0], m["p"][2], phi, V[3], V[5], -V[1]], atol=1e-12)


def test_torque_limits_clip(control_plant):
    plant, h = control_plant
    ctrl = CartesianImpedanceController(plant, h.tool_frame, q_nominal=NOMINAL_Q)
    ctx = ctrl.CreateDefaultContext()
    xi = _nominal_xi(plant, h.tool_frame)
    _fix_inputs(ctrl, ctx, xi[:2] + [0.5, 0.0], xi[2], [0, 0], 0, 3000.0, NOMINAL_Q, np.zeros(7))
    tau = ctrl.get_actuation_output_port().Eval(ctx)
    res = ctrl.result(ctx)
    limits = plant.GetEffortUpperLimits()
    assert np.any(np.abs(res.tau_unclipped) > limits)
    np.testing.assert_allclose(tau, np.clip(res.tau_unclipped, -limits, limits))


# ----------------------------------------------------------- numpy core
def test_core_batched_equals_single(control_plant):
    plant, h = control_plant
    rng = np.random.default_rng(3)
    qs = NOMINAL_Q + rng.uniform(-0.2, 0.2, (3, 7))
    vs = rng.uniform(-0.3, 0.3, (3, 7))
    ms = [_model(plant, h.tool_frame, q, v) for q, v in zip(qs, vs)]
    gains = C.CartesianImpedanceGains(omega_max=80.0)
    args = dict(x_ref=rng.uniform(0.5, 0.7, (3, 2)), phi_ref=rng.uniform(-0.3, 0.3, 3),
                v_ref=rng.normal(size=(3, 2)) * 0.1, omega_ref=rng.normal(size=3) * 0.1,
                stiffness=np.array([150.0, 400.0, 5000.0]))
    batched = C.cartesian_impedance_torque(
        q=qs, v=vs, J_spatial=np.stack([m["J"] for m in ms]), M=np.stack([m["M"] for m in ms]),
        tau_g=np.stack([m["g"] for m in ms]), p_WT=np.stack([m["p"] for m in ms]),
        R_WT=np.stack([m["R"] for m in ms]), gains=gains, q_nominal=NOMINAL_Q,
        torque_limits=plant.GetEffortUpperLimits(), **args)
    for i, m in enumerate(ms):
        single = C.cartesian_impedance_torque(
            q=qs[i], v=vs[i], J_spatial=m["J"], M=m["M"], tau_g=m["g"], p_WT=m["p"],
            R_WT=m["R"], gains=gains, q_nominal=NOMINAL_Q,
            torque_limits=plant.GetEffortUpperLimits(),
            **{k: a[i] for k, a in args.items()})
        np.testing.assert_allclose(batched.tau[i], single.tau, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(batched.xi[i], single.xi, atol=1e-12)
    assert batched.stiffness[2] == gains.s_max
    assert np.all(batched.omega <= 80.0 + 1e-9)


def test_core_damping_nullspace_and_capping(control_plant):
    plant, h = control_plant
    m = _model(plant, h.tool_frame, NOMINAL_Q, np.zeros(7))
    Jt = C.task_jacobian(m["J"])
    np.testing.assert_array_equal(Jt, C.SPATIAL_TO_TASK @ m["J"])
    Lam, A, MiJt = C.task_inertia(Jt, m["M"], reg=0.0)
    K = C.task_stiffness(400.0, C.CartesianImpedanceGains())
    imp = C.task_impedance(K, A, 1.0)
    # modal damping: Lambda^-1 D = 2 (Lambda^-1 K)^1/2 ; stiffness unchanged without a cap
    np.testing.assert_allclose(imp.K, np.diag(K))
    np.testing.assert_allclose(imp.Lambda, Lam, rtol=1e-8)
    sq = np.real(scipy.linalg.sqrtm(A @ np.diag(K)))
    np.testing.assert_allclose(A @ imp.D, 2 * sq, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(imp.omega, C.modal_frequencies(K, A))
    # cap: no mode above omega_max, the slow modes untouched
    capped = C.task_impedance(K, A, 1.0, omega_max=60.0)
    w = np.sqrt(np.linalg.eigvals(A @ capped.K).real)
    assert np.max(w) <= 60.0 + 1e-6
    np.testing.assert_allclose(np.sort(w)[:3], imp.omega[:3], rtol=1e-8)
    # dynamically consistent nullspace: N^T tau0 causes no task acceleration
    NT = C.nullspace_projector(Jt, Lam, MiJt)
    tau0 = np.arange(7.0)
    np.testing.assert_allclose(Jt @ np.linalg.solve(m["M"], NT @ tau0), 0, atol=1e-10)
    assert np.linalg.matrix_rank(NT, tol=1e-8) == 1


def test_phi_convention_and_rotation_error():
    for phi in (-2.0, -0.3, 0.0, 0.4, 3.0):
        R = C.planar_rotation(phi)
        assert C.planar_pose(np.zeros(3), R)[2] == pytest.approx(phi)
        np.testing.assert_allclose(R @ [1, 0, 0], [np.cos(phi), 0, np.sin(phi)], atol=1e-15)
    # phi > 0 lifts the tool's +x axis; e_phi = phi_ref - phi, wrapped
    e = C.task_error(np.zeros(3), C.planar_rotation(3.0), [0, 0], -3.0)
    assert e[2] == pytest.approx(2 * np.pi - 6.0)
    rots = Rotation.random(20, random_state=1)
    np.testing.assert_allclose(C.rotation_log(rots.as_matrix()), rots.as_rotvec(), atol=1e-9)
    for r in rots[:5]:
        np.testing.assert_allclose(C.rotation_log(r.as_matrix()), r.as_rotvec(), atol=1e-9)
    near_pi = Rotation.from_rotvec([0.0, 0.0, np.pi - 1e-5])
    np.testing.assert_allclose(C.rotation_log(near_pi.as_matrix()), near_pi.as_rotvec(),
                               atol=1e-8)
    assert C.settling_time(2.0, 1.0) == pytest.approx(5.8339 / 2.0, rel=1e-4)


# ------------------------------------------------------ closed-loop tests
def _closed_loop(s, x_offset=0.0, gains=None, duration=2.0):
    """Discrete plant (DT) with the controller; constant reference at the nominal pose."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(DT))
    h = load_iiwa_shovel(plant, include_gravel_box=False)
    plant.Finalize()
    cplant, ch = make_control_plant()
    ctrl = builder.AddSystem(CartesianImpedanceController(
        cplant, ch.tool_frame, gains=gains, q_nominal=NOMINAL_Q, time_step=DT))
    xi0 = _nominal_xi(cplant, ch.tool_frame)
    refs = {"x_ref": xi0[:2] + [x_offset, 0.0], "phi_ref": [xi0[2]], "v_ref": [0.0, 0.0],
            "omega_ref": [0.0], "stiffness": [s]}
    for name, value in refs.items():
        src = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
        builder.Connect(src.get_output_port(), ctrl.get_reference_input_port(name))
    builder.Connect(plant.get_state_output_port(h.iiwa), ctrl.get_state_input_port())
    builder.Connect(ctrl.get_actuation_output_port(), plant.get_actuation_input_port(h.iiwa))
    log = LogVectorOutput(ctrl.get_task_state_output_port(), builder, publish_period=DT)
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(duration)
    data = log.FindLog(sim.get_context())
    return data.sample_times(), data.data(), xi0, plant, sim.get_context(), cplant, ch


def test_gravity_compensation_holds_the_arm_still():
    t, x, xi0, plant, ctx, _, ch = _closed_loop(400.0, duration=2.0)
    assert t[-1] == pytest.approx(2.0)
    drift = np.max(np.abs(x[:2] - xi0[:2, None]))
    assert drift < 1e-3
    assert drift < 1e-6  # in fact exact up to round-off: the model is the plant
    q = plant.GetPositions(plant.GetMyContextFromRoot(ctx))
    np.testing.assert_allclose(q, NOMINAL_Q, atol=1e-5)


def test_step_in_x1_settles_like_the_analytic_second_order_system():
    s, step = 1000.0, 0.02
    cplant, ch = make_control_plant()
    m = _model(cplant, ch.tool_frame, NOMINAL_Q, np.zeros(7))
    Lam = C.task_inertia(C.task_jacobian(m["J"]), m["M"])[0]
    omega_n = np.sqrt(s / Lam[0, 0])
    t_s = C.settling_time(omega_n, 1.0, 0.02)
    assert t_s == pytest.approx(5.834 / omega_n, rel=1e-3)
    t, x, xi0, *_ = _closed_loop(s, x_offset=step, duration=1.2 * t_s + 0.3)
    err = x[0] - (xi0[0] + step)
    outside = np.nonzero(np.abs(err) > 0.02 * step)[0]
    t_settle = t[outside[-1] + 1]
    assert t_settle <= 1.2 * t_s
    assert t_settle >= 0.8 * t_s  # and it is not trivially fast either
    assert np.max(err) < 0.02 * step  # (critically damped: no overshoot beyond the band)


# ----------------------------------------------------- parameters, errors
def test_parameters_through_the_context(controller, control_plant):
    plant, h = control_plant
    ctx = controller.CreateDefaultContext()
    xi = _nominal_xi(plant, h.tool_frame)
    v = np.full(7, 0.1)
    _fix_inputs(controller, ctx, xi[:2] + [0.01, 0.0], xi[2], [0, 0], 0, 400.0, NOMINAL_Q, v)
    tau0 = controller.get_actuation_output_port().Eval(ctx).copy()
    assert controller.get_gains(ctx) == C.CartesianImpedanceGains()
    controller.set_gains(ctx, {"damping_ratio": 0.5})
    assert controller.get_gains(ctx).damping_ratio == 0.5
    tau1 = controller.get_actuation_output_port().Eval(ctx).copy()
    assert not np.allclose(tau0, tau1)
    controller.set_gains(ctx, C.CartesianImpedanceGains())
    np.testing.assert_allclose(controller.get_actuation_output_port().Eval(ctx), tau0)
    controller.set_q_nominal(ctx, NOMINAL_Q + 0.1)
    np.testing.assert_allclose(controller.get_q_nominal(ctx), NOMINAL_Q + 0.1)
    assert not np.allclose(controller.get_actuation_output_port().Eval(ctx), tau0)
    # stiffness clamping: above s_max acts like s_max; applied_stiffness reports it
    controller.set_q_nominal(ctx, NOMINAL_Q)
    controller.set_gains(ctx, {"s_max": 500.0})
    controller.get_reference_input_port("stiffness").FixValue(ctx, [5000.0])
    tau_hi = controller.get_actuation_output_port().Eval(ctx).copy()
    assert controller.GetOutputPort("applied_stiffness").Eval(ctx)[0] == 500.0
    controller.get_reference_input_port("stiffness").FixValue(ctx, [500.0])
    np.testing.assert_allclose(controller.get_actuation_output_port().Eval(ctx), tau_hi)
    # time_step caps the modal frequencies of the default gains
    ctrl_dt = CartesianImpedanceController(plant, h.tool_frame, time_step=0.005)
    cdt = ctrl_dt.CreateDefaultContext()
    assert ctrl_dt.get_gains(cdt).omega_max == pytest.approx(OMEGA_DT_MAX / 0.005)
    # invalid gains
    with pytest.raises(ValueError, match="s_max"):
        controller.set_gains(ctx, {"s_min": 100.0, "s_max": 50.0})
    with pytest.raises(ValueError, match="damping_ratio"):
        controller.set_gains(ctx, {"damping_ratio": -1.0})
    with pytest.raises(ValueError, match="unknown gain"):
        controller.set_gains(ctx, {"stiffnes": 1.0})
    with pytest.raises(ValueError, match="q_nominal"):
        controller.set_q_nominal(ctx, np.zeros(6))


def test_bad_inputs_give_clear_errors(controller, control_plant):
    plant, h = control_plant
    ctx = controller.CreateDefaultContext()
    xi = _nominal_xi(plant, h.tool_frame)
    _fix_inputs(controller, ctx, xi[:2], xi[2], [0, 0], 0, 400.0, NOMINAL_Q, np.zeros(7))
    controller.get_actuation_output_port().Eval(ctx)
    controller.get_reference_input_port("x_ref").FixValue(ctx, [np.nan, 0.1])
    with pytest.raises(ValueError, match="input port 'x_ref' must be finite"):
        controller.get_actuation_output_port().Eval(ctx)
    controller.get_reference_input_port("x_ref").FixValue(ctx, xi[:2])
    controller.get_reference_input_port("omega_ref").FixValue(ctx, [np.inf])
    with pytest.raises(ValueError, match="input port 'omega_ref' must be finite"):
        controller.get_actuation_output_port().Eval(ctx)
    controller.get_reference_input_port("omega_ref").FixValue(ctx, [0.0])
    controller.get_reference_input_port("stiffness").FixValue(ctx, [-400.0])
    with pytest.raises(ValueError, match="input port 'stiffness' must be >= 0"):
        controller.get_actuation_output_port().Eval(ctx)
    with pytest.raises(ValueError, match="stiffness"):
        controller.GetOutputPort("applied_stiffness").Eval(ctx)
    controller.get_reference_input_port("stiffness").FixValue(ctx, [400.0])
    controller.get_state_input_port().FixValue(ctx, np.r_[np.full(7, np.nan), np.zeros(7)])
    with pytest.raises(ValueError, match="'state' has non-finite"):
        controller.get_actuation_output_port().Eval(ctx)
    # the numpy core validates too
    m = _model(plant, h.tool_frame, NOMINAL_Q, np.zeros(7))
    kw = dict(q=NOMINAL_Q, v=np.zeros(7), J_spatial=m["J"], M=m["M"], tau_g=m["g"],
              p_WT=m["p"], R_WT=m["R"], x_ref=xi[:2], phi_ref=0.0, v_ref=[0, 0],
              omega_ref=0.0, gains=C.CartesianImpedanceGains(), q_nominal=NOMINAL_Q)
    with pytest.raises(ValueError, match="'stiffness' must be >= 0"):
        C.cartesian_impedance_torque(stiffness=-1.0, **kw)
    with pytest.raises(ValueError, match="'phi_ref' must be finite"):
        C.cartesian_impedance_torque(stiffness=1.0, **{**kw, "phi_ref": np.nan})
    with pytest.raises(ValueError, match="mode must be one of"):
        C.cartesian_impedance_torque(stiffness=1.0, damping_mode="critical", **kw)


def test_bad_construction(control_plant):
    plant, h = control_plant
    with pytest.raises(ValueError, match="damping_mode"):
        CartesianImpedanceController(plant, h.tool_frame, damping_mode="critical")
    with pytest.raises(TypeError, match="MultibodyPlant"):
        CartesianImpedanceController(object(), h.tool_frame)
    other = MultibodyPlant(0.0)
    load_iiwa_shovel(other)  # unfinalized
    with pytest.raises(ValueError, match="finalized"):
        CartesianImpedanceController(other, h.tool_frame)
    with pytest.raises(ValueError, match="torque_limits"):
        CartesianImpedanceController(plant, h.tool_frame, torque_limits=-np.ones(7))
    with pytest.raises(ValueError, match="gains.k_null"):
        CartesianImpedanceController(plant, h.tool_frame, gains={"k_null": -1.0})
