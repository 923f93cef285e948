"""The control basis's linear algebra: damped pseudo-inverse, null space, composition."""

import numpy as np
import pytest

from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

from dexter_drake import control_basis as cb


def _random_jacobian(rng, m, n):
    return rng.normal(size=(m, n))


def test_damped_pinv_matches_moore_penrose_when_undamped():
    rng = np.random.default_rng(1)
    J = _random_jacobian(rng, 3, 7)
    dut = cb.damped_pinv(J, 0.0)
    np.testing.assert_allclose(dut, np.linalg.pinv(J), atol=1e-10)


def test_damped_pinv_stays_bounded_at_a_singularity():
    J = np.array([[1.0, 0.0], [1.0, 1e-9]])  # rank 1 to machine precision
    dut = cb.damped_pinv(J, 0.05)
    assert np.all(np.isfinite(dut))
    # Along the singular direction the gain is s / (s^2 + lambda^2) <= 1 / (2 lambda).
    assert np.linalg.norm(dut, 2) <= 1.0 / (2 * 0.05) + 1e-9
    assert np.linalg.norm(np.linalg.pinv(J, rcond=0.0), 2) > 1e6  # the undamped inverse explodes


def test_nullspace_projector_removes_the_task_motion():
    rng = np.random.default_rng(2)
    J = _random_jacobian(rng, 3, 7)
    dut = cb.nullspace_projector(J, 1e-9)
    v = rng.normal(size=7)
    np.testing.assert_allclose(J @ (dut @ v), np.zeros(3), atol=1e-9)
    np.testing.assert_allclose(dut @ dut, dut, atol=1e-9)  # idempotent


def test_controller_increment_is_a_gauss_newton_step_and_saturates():
    rng = np.random.default_rng(3)
    J = _random_jacobian(rng, 3, 7)
    e = np.array([0.01, -0.02, 0.005])
    dut = cb.controller_increment(J, e, gain=0.5, damping=0.0)
    np.testing.assert_allclose(J @ dut, -0.5 * e, atol=1e-12)  # the task error shrinks by the gain
    big = cb.controller_increment(J, 100 * e, gain=0.5, damping=0.0, max_step=0.01)
    assert np.max(np.abs(big)) == pytest.approx(0.01)
    unsat = cb.controller_increment(J, 100 * e, gain=0.5, damping=0.0)
    np.testing.assert_allclose(big / np.linalg.norm(big), unsat / np.linalg.norm(unsat), atol=1e-12)


def test_weighted_increment_keeps_the_task_step_and_shifts_it_off_light_joints():
    rng = np.random.default_rng(5)
    J = _random_jacobian(rng, 2, 6)
    e = np.array([0.01, -0.02])
    w = np.array([1.0, 1.0, 1.0, 0.05, 0.05, 0.05])
    dut = cb.controller_increment(J, e, gain=0.5, damping=0.0, weights=w)
    plain = cb.controller_increment(J, e, gain=0.5, damping=0.0)
    np.testing.assert_allclose(J @ dut, -0.5 * e, atol=1e-12)  # the same task step ...
    # ... with a smaller share on the lightly weighted joints than the unweighted step's
    assert np.linalg.norm(dut[3:]) < 0.1 * np.linalg.norm(plain[3:])
    # and it is the least |W^-1 delta| among the steps that achieve it
    N = np.eye(6) - np.linalg.pinv(J) @ J
    other = dut + N @ rng.normal(size=6) * 1e-3
    assert np.linalg.norm(dut / w) < np.linalg.norm(other / w)
    np.testing.assert_allclose(cb.controller_increment(J, e, 0.5, 0.0, weights=np.ones(6)), plain, atol=1e-12)


def test_touch_on_hand_and_arm_relieves_a_pinned_fingertip_mostly_through_the_fingers():
    from dexter_drake.potentials import TouchParameters
    from dexter_drake.control_laws import TouchLaw

    with pytest.raises(ValueError, match="drive_base"):
        TouchLaw(4, [1, 2, 3], drive_base=True)
    params = TouchParameters(stiffness=2000.0, servo_stiffness=0.8, base_servo_stiffness=(50.0,) * 7)
    rng = np.random.default_rng(6)
    u = {"sigma": np.array([0.0, 0.0, 16.0] + [0.0] * 6),  # fingertip 1 pinned with 16 N along +z
         "position": np.array([0.0, 0.5, 0.5, 0.5])}
    for i in (1, 2, 3):
        u[f"tip{i}_jacobian"] = rng.normal(scale=0.05, size=(6, 4)).ravel()
        u[f"tip{i}_base_jacobian"] = rng.normal(scale=0.3, size=(6, 7)).ravel()
    hand_only = TouchLaw(4, [1, 2, 3], n_base=7, params=params)
    for weight in (1.0, 0.05):
        dut = TouchLaw(4, [1, 2, 3], n_base=7, params=params, drive_base=True, base_weight=weight)
        assert (dut.n, dut.jacobian_columns, hand_only.n) == (11, 11, 4)
        defined, phi, grad, J = dut.evaluate(u, np.zeros(0))
        assert defined
        delta = cb.controller_increment(J[:, :dut.n], grad, 0.1, 0.0, weights=dut.increment_weights)
        relief = J[0] @ delta
        assert relief < 0  # the pinned fingertip's force falls ...
        arm_share = (J[0, 4:] @ delta[4:]) / relief
        # ... mostly through the arm (its Jacobian entries are larger) at weight 1, mostly
        # through the fingers at 0.05, with the arm still taking part
        assert (arm_share > 0.5) if weight == 1.0 else (0.0 < arm_share < 0.2), (weight, arm_share)


def test_compose_keeps_the_superior_task_and_bounds_the_inferior():
    rng = np.random.default_rng(4)
    J_sup, J_inf = _random_jacobian(rng, 3, 7), _random_jacobian(rng, 2, 7)
    d_sup = cb.controller_increment(J_sup, np.array([0.01, 0.0, -0.01]), 0.5, 0.0)
    d_inf = rng.normal(size=7)  # much larger than the superior's increment
    dut = cb.compose([cb.Level(d_sup, J_sup), cb.Level(d_inf, J_inf)], ratio=1.0)
    # The superior's task sees exactly its own increment ...
    np.testing.assert_allclose(J_sup @ dut, J_sup @ d_sup, atol=1e-8)
    # ... and the inferior's share is bounded relative to the superior's.
    assert np.linalg.norm(dut - d_sup) <= np.linalg.norm(d_sup) + 1e-12
    assert np.linalg.norm(dut - d_sup) > 0.0


def test_compose_three_levels_respects_every_superior():
    rng = np.random.default_rng(5)
    Js = [_random_jacobian(rng, 2, 7) for _ in range(3)]
    ds = [rng.normal(size=7) * s for s in (1.0, 1.0, 1.0)]
    dut = cb.compose([cb.Level(d, J) for d, J in zip(ds, Js)], ratio=10.0)
    np.testing.assert_allclose(Js[0] @ dut, Js[0] @ ds[0], atol=1e-7)
    # The second level's task sees its own projected step and nothing from the third.
    two = cb.compose([cb.Level(d, J) for d, J in zip(ds[:2], Js[:2])], ratio=10.0)
    np.testing.assert_allclose(Js[1] @ dut, Js[1] @ two, atol=1e-7)


def test_undefined_superior_leaves_the_inferior_free():
    rng = np.random.default_rng(6)
    J_sup, J_inf = _random_jacobian(rng, 2, 4), _random_jacobian(rng, 2, 4)
    d_inf = rng.normal(size=4)
    dut = cb.compose([cb.Level(np.zeros(4), J_sup, defined=False), cb.Level(d_inf, J_inf)])
    np.testing.assert_allclose(dut, d_inf)


def test_compose_and_pinv_differentiate_with_autodiff():
    J0 = np.array([[1.0, 0.2, 0.0], [0.0, 1.0, 0.3]])
    x = InitializeAutoDiff(np.array([0.5, -0.2]))
    J = J0.astype(object) * 1.0
    J[0, 0] = J[0, 0] + x[0, 0]
    grad = np.array([x[1, 0], x[0, 0] * 0.0 + 0.1], dtype=object)
    delta = cb.controller_increment(J, grad, 0.5, 0.01, max_step=1.0)
    value = ExtractValue(delta).ravel()
    J_float = J0.copy()
    J_float[0, 0] += 0.5
    expected = cb.controller_increment(J_float, np.array([-0.2, 0.1]), 0.5, 0.01)
    np.testing.assert_allclose(value, expected, atol=1e-12)
    # Finite-difference check of the derivative with respect to x[1].
    h = 1e-6
    fd = (cb.controller_increment(J_float, np.array([-0.2 + h, 0.1]), 0.5, 0.01) - expected) / h
    np.testing.assert_allclose(ExtractGradient(delta)[:, 1], fd, atol=1e-5)


def test_compose_rejects_no_levels():
    with pytest.raises(ValueError):
        cb.compose([])


# ------------------------------------------------------------------------------------------------
# The systems: controller naming and outputs, scalar conversion, the predicate evaluator.
# ------------------------------------------------------------------------------------------------

def _reach_inputs(dut, context, target, found=1.0):
    from dexter_drake import perception as P

    sigma = np.zeros(P.STEREO_SIZE)
    sigma[P.STEREO_FOUND], sigma[P.STEREO_X] = found, target
    jac = np.zeros((6, 7))
    jac[3:6, :3] = np.eye(3)
    dut.GetInputPort("sigma").FixValue(context, sigma)
    dut.GetInputPort("hand_pose").FixValue(context, np.concatenate([np.zeros(3), np.eye(3).ravel()]))
    dut.GetInputPort("hand_jacobian").FixValue(context, jac.ravel())


def test_controller_is_named_by_its_parts_and_descends():
    from dexter_drake.control_config import Gains
    from dexter_drake.control_laws import ReachLaw
    from dexter_drake.systems.controllers import Controller

    dut = Controller(ReachLaw(7, sigma="stereo.blue", tau="left_arm", gains=Gains(0.5, 0.0, None)), 0.04)
    assert dut.get_name() == "reach(sigma=stereo.blue, tau=left_arm)" == dut.controller_name
    context = dut.CreateDefaultContext()
    dut.GetInputPort("enable").FixValue(context, [1.0])
    _reach_inputs(dut, context, [0.1, -0.2, 0.3])
    delta = dut.GetOutputPort("delta_tau").Eval(context)
    np.testing.assert_allclose(delta[:3], 0.5 * np.array([0.1, -0.2, 0.3]), atol=1e-12)
    assert np.all(delta[3:] == 0.0)
    assert dut.GetOutputPort("phi").Eval(context)[0] == pytest.approx(0.5 * 0.14)
    assert dut.GetOutputPort("defined").Eval(context)[0] == 1.0


def test_controller_not_running_or_without_stimulus_outputs_exactly_zero():
    from dexter_drake.control_laws import ReachLaw
    from dexter_drake.systems.controllers import Controller

    dut = Controller(ReachLaw(7), 0.04)
    context = dut.CreateDefaultContext()
    _reach_inputs(dut, context, [0.1, 0.0, 0.0])
    dut.GetInputPort("enable").FixValue(context, [0.0])
    assert np.all(dut.GetOutputPort("delta_tau").Eval(context) == 0.0)
    assert dut.GetOutputPort("defined").Eval(context)[0] == 0.0
    dut.GetInputPort("enable").FixValue(context, [1.0])
    _reach_inputs(dut, context, [0.1, 0.0, 0.0], found=0.0)
    assert np.all(dut.GetOutputPort("delta_tau").Eval(context) == 0.0)
    assert dut.GetOutputPort("phi").Eval(context)[0] == 0.0


def test_controllers_scalar_convert_for_linearize():
    from dexter_drake.control_laws import ReachLaw
    from dexter_drake.systems.controllers import Controller, LevelSpec, PrioritizedComposite

    for dut in (Controller(ReachLaw(7), 0.04), PrioritizedComposite(7, [LevelSpec("a", 3, tuple(range(7)))])):
        converted = dut.ToAutoDiffXd()
        assert converted.num_output_ports() == dut.num_output_ports()


def test_predicate_evaluator_x_dash_0_1():
    from dexter_drake.predicate import Predicate, QuiescenceConfig
    from dexter_drake.systems.predicates import PredicateEvaluator

    dut = PredicateEvaluator("c", QuiescenceConfig(epsilon=0.01, filter_time_constant=0.0, hold=0.1), period=0.05)
    context = dut.CreateDefaultContext()

    def step(phi, defined=1.0, enable=1.0):
        dut.GetInputPort("phi").FixValue(context, [phi])
        dut.GetInputPort("defined").FixValue(context, [defined])
        dut.GetInputPort("enable").FixValue(context, [enable])
        context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector())
        return dut.predicate(context)

    assert step(1.0, enable=0.0) == Predicate.UNKNOWN
    assert step(1.0, defined=0.0) == Predicate.UNDEFINED
    seen = [step(1.0 * 0.5 ** k) for k in range(30)]
    assert seen[0] == Predicate.TRANSIENT and seen[-1] == Predicate.QUIESCENT
    first_one = seen.index(Predicate.QUIESCENT)
    assert all(p == Predicate.TRANSIENT for p in seen[:first_one])
    assert all(p == Predicate.QUIESCENT for p in seen[first_one:])  # no chatter
    assert dut.GetOutputPort("predicate").Eval(context)[0] == 1.0
    assert np.isfinite(dut.GetOutputPort("phi_dot").Eval(context)[0])
    assert step(np.nan) == Predicate.UNDEFINED and dut.GetOutputPort("phi_dot").Eval(context)[0] == 0.0


def test_reach_target_memory_expires():
    from dexter_drake.control_laws import ReachLaw
    from dexter_drake.systems.controllers import Controller

    dut = Controller(ReachLaw(7, hold_time=0.2, period=0.04), period=0.04)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("enable").FixValue(context, [1.0])

    def update():
        context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector())

    _reach_inputs(dut, context, [0.1, 0.0, 0.0])
    update()
    _reach_inputs(dut, context, [0.0, 0.0, 0.0], found=0.0)  # the hand hides the object
    defined = []
    for _ in range(8):
        defined.append(dut.GetOutputPort("defined").Eval(context)[0])
        if defined[-1]:
            assert np.linalg.norm(dut.GetOutputPort("delta_tau").Eval(context)) > 0.0
        update()
    assert defined[:5] == [1.0] * 5 and defined[-1] == 0.0
    # Stopping the reach forgets the target at once.
    _reach_inputs(dut, context, [0.1, 0.0, 0.0])
    update()
    dut.GetInputPort("enable").FixValue(context, [0.0])
    update()
    dut.GetInputPort("enable").FixValue(context, [1.0])
    _reach_inputs(dut, context, [0.0, 0.0, 0.0], found=0.0)
    assert dut.GetOutputPort("defined").Eval(context)[0] == 0.0
