"""Potentials: analytic gradients, a single minimum, the contact potential and saccade targets."""

import numpy as np
import pytest

from dexter_drake import potentials as pot


def _numeric_gradient(f, y, h=1e-6):
    g = np.zeros_like(y)
    for i in range(len(y)):
        d = np.zeros_like(y)
        d[i] = h
        g[i] = (f(y + d) - f(y - d)) / (2 * h)
    return g


@pytest.mark.parametrize("fn", [pot.track_potential, pot.reach_potential, pot.saccade_potential])
def test_gradient_is_analytic_and_exact(fn):
    rng = np.random.default_rng(0)
    ref = rng.normal(size=3)
    for _ in range(5):
        y = rng.normal(size=3)
        phi, grad = fn(y, ref)
        np.testing.assert_allclose(grad, _numeric_gradient(lambda v: fn(v, ref)[0], y), atol=1e-6)
        assert phi >= 0.0


def test_quadratic_potential_has_a_single_minimum():
    """Zero value and gradient at the reference only; everywhere else the gradient points away
    from the reference (so no other stationary point, and descent reaches the reference)."""
    ref = np.array([0.3, -0.1])
    phi, grad = pot.reach_potential(ref, ref)
    assert phi == pytest.approx(0.0, abs=1e-15) and np.allclose(grad, 0.0, atol=1e-12)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41)), -1).reshape(-1, 2)
    grid = grid[np.linalg.norm(grid - ref, axis=1) > 1e-6]
    for y in grid:
        phi, grad = pot.reach_potential(y, ref)
        assert phi > 0.0
        assert grad @ (y - ref) > 0.0


def test_joint_limit_potential_is_minimal_at_mid_range():
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 2.0])
    phi_mid, grad_mid = pot.joint_limit_potential((lo + hi) / 2, lo, hi)
    phi_edge, grad_edge = pot.joint_limit_potential(hi, lo, hi)
    assert phi_mid == 0.0 and np.allclose(grad_mid, 0.0)
    assert phi_edge == pytest.approx(1.0)  # 1/2 per joint at a limit
    assert np.all(grad_edge > 0)
    with pytest.raises(ValueError):
        pot.joint_limit_potential(lo, hi, lo)


def test_touch_undefined_without_contact():
    forces = np.zeros(9)
    defined, *_ = pot.touch_task(forces, np.zeros((9, 4)), [1, 2, 3], pot.TouchParameters())
    assert not defined


def test_touch_jacobian_and_guarded_move():
    params = pot.TouchParameters(reference_force=2.0, contact_threshold=0.3, stiffness=1000.0, closing_lever=0.01)
    forces = np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # finger 1 presses along +z
    tips = np.zeros((9, 4))
    tips[0:3, 1] = [0.0, 0.0, -0.05]  # closing finger 1 moves its tip into the surface (-z)
    q = np.array([0.0, 0.5, 0.5, 0.5])
    closed = np.array([2.0, 2.0, 2.0])
    defined, phi, grad, J = pot.touch_task(forces, tips, [1, 2, 3], params, q, closed)
    assert defined
    # Contact row: d|f|/dq1 = -k n . J = -1000 * (0,0,1).(0,0,-0.05) = 50 N/rad.
    assert J[0, 1] == pytest.approx(50.0)
    # Uncontacted fingers: y = -k lever (closed - q) and a row k lever on their own joint.
    assert J[1, 2] == pytest.approx(10.0) and J[2, 3] == pytest.approx(10.0)
    expected_y = np.array([3.0, -10.0 * 1.5, -10.0 * 1.5])
    np.testing.assert_allclose(grad, expected_y - 2.0)
    assert phi == pytest.approx(0.5 * np.sum((expected_y - 2.0) ** 2))
    # The guarded move closes the uncontacted fingers: the step -J# grad is positive on q2, q3.
    step = -np.linalg.pinv(J) @ grad
    assert step[2] > 0 and step[3] > 0
    assert step[1] < 0  # finger 1 presses too hard (3 N > 2 N): it opens


def test_touch_stiffness_includes_the_arm_servos_in_series():
    # One fingertip pressing along +z; its tip moves -0.05 m/rad with the flexion joint
    # (column 1) and -0.5 m/rad with the one base joint (column 4, the arm).
    forces = np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    tips = np.zeros((9, 5))
    tips[0:3, 1] = [0.0, 0.0, -0.05]
    tips[0:3, 4] = [0.0, 0.0, -0.5]
    hand_only = pot.TouchParameters(stiffness=1000.0, servo_stiffness=0.8)
    with_arm = pot.TouchParameters(stiffness=1000.0, servo_stiffness=0.8, base_servo_stiffness=(50.0,))
    _, _, _, J_hand = pot.touch_task(forces, tips, [1, 2, 3], hand_only)
    _, _, _, J_arm = pot.touch_task(forces, tips, [1, 2, 3], with_arm)
    k_hand = 1.0 / (1.0 / 1000.0 + 0.05 ** 2 / 0.8)
    k_arm = 1.0 / (1.0 / 1000.0 + 0.05 ** 2 / 0.8 + 0.5 ** 2 / 50.0)
    assert J_hand[0, 1] == pytest.approx(k_hand * 0.05)
    assert J_arm[0, 1] == pytest.approx(k_arm * 0.05) and J_arm[0, 4] == pytest.approx(k_arm * 0.5)
    assert k_arm < k_hand  # the arm's servo makes the pinned fingertip softer


def test_saccade_grid_visits_every_cell_before_repeating():
    dut = pot.SaccadeGrid((-1.0, 1.0), (-0.5, 0.5), (3, 2))
    visits = np.zeros(dut.size)
    gaze = np.zeros(2)
    order = []
    for _ in range(dut.size):
        k = dut.next_target(visits, gaze)
        order.append(k)
        visits[k] += 1
        gaze = dut.centre(k)
    assert sorted(order) == list(range(dut.size))
    assert dut.cell_of(dut.centre(4)) == 4
    assert dut.cell_of(np.array([10.0, 10.0])) == dut.size - 1  # clamped
