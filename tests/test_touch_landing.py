"""The touch's guarded move (issue 14): a finger not in contact closes at the hand's
joint speed, so a touch that lands on one fingertip quiesces sooner, with contact.

The loop is the stability analysis' (diagrams/stability_loops.limb_loop): the limb
layer the schema station builds, closed through the motor-unit model on a compliant
ball, no physics. The ball is put against finger 1 alone, pressing it (the landing
the station's reach makes), so the other two fingers make their guarded move in free
space; the touch predicate is the shipped detector on the touch's phi.
"""

import dataclasses

import numpy as np
import pytest

from pydrake.systems.analysis import Simulator

from dexter_drake import control_basis, predicate
from dexter_drake.app.stability import REACH_POSTURE
from dexter_drake.control_config import ArmControl, ConfigError, quiescence_config, validate_control, ControlConfig
from dexter_drake.control_laws import TouchLaw
from dexter_drake.diagrams import stability_loops as L
from dexter_drake.diagrams.control import HAND_PRESHAPE

#: The guarded move as it was before issue 14's seventh session (every touch joint 0.03 rad).
OLD = {"closing_max_step": 0.03, "closing_lever": 0.005}


@pytest.fixture(scope="module")
def plant_and_ball():
    plant = L.arm_hand_plant()
    context = plant.CreateDefaultContext()
    L.set_arm(plant, context, REACH_POSTURE)
    L.set_hand(plant, context, HAND_PRESHAPE)
    hand = plant.GetModelInstanceByName("right_hand")
    tips = np.array([plant.GetFrameByName(f"finger{i}_tip", hand).CalcPoseInWorld(context).multiply([0, 0, 0.006])
                     for i in (1, 2, 3)])
    # Beyond fingertip 1, away from the other two, 2 mm into it: finger 1 presses, 2 and 3 are free.
    out = tips[0] - tips.mean(axis=0)
    ball = tips[0] + out / np.linalg.norm(out) * (L.BALL_RADIUS + L.TIP_RADIUS - 0.002)
    return plant, tips, ball


def touch_from_one_fingertip(config: ArmControl, plant, tips, ball, seconds: float = 6.0):
    """(time the touch predicate first reads 1 or None, fingertip forces then, forces at the start)."""
    loop = L.limb_loop(config, plant, tips[0], ball, enabled=("touch",))
    context = loop.diagram.CreateDefaultContext()
    loop.motor.set_positions(loop.motor.GetMyMutableContextFromRoot(context),
                             np.concatenate([REACH_POSTURE, HAND_PRESHAPE]))
    simulator = Simulator(loop.diagram, context)
    simulator.Initialize()
    touch = loop.limb.touch
    touch_context = touch.GetMyContextFromRoot(context)
    detector, state = quiescence_config(config.touch_predicate), predicate.initial_state()

    def forces():
        f = np.asarray(loop.diagram.GetOutputPort("forces").Eval(context)).reshape(3, 3)
        return np.linalg.norm(f, axis=1)

    start = forces()
    for k in range(1, int(round(seconds / config.period)) + 1):
        simulator.AdvanceTo(k * config.period)
        defined = touch.GetOutputPort("defined").Eval(touch_context)[0] > 0.5
        phi = float(touch.GetOutputPort("phi").Eval(touch_context)[0]) if defined else float("nan")
        state = predicate.quiescence_step(state, phi, config.period, detector, running=True, defined=defined)
        if predicate.predicate_of(state) == predicate.QUIESCENT:
            return k * config.period, forces(), start
    return None, forces(), start


def test_touch_from_one_pressing_fingertip_quiesces_sooner_with_contact(plant_and_ball):
    plant, tips, ball = plant_and_ball
    now, f_now, start = touch_from_one_fingertip(ArmControl(), plant, tips, ball)
    assert start[0] > 3 * ArmControl().reference_force and np.all(start[1:] == 0.0)  # pressing, two free
    assert now is not None and now <= 3.0, now
    # Honest quiescence: finger 1 holds the reference force, the free fingers met nothing.
    assert abs(f_now[0] - ArmControl().reference_force) < 0.1 and np.all(f_now[1:] == 0.0), f_now
    old, f_old, _ = touch_from_one_fingertip(dataclasses.replace(ArmControl(), **OLD), plant, tips, ball)
    assert old is not None and abs(f_old[0] - ArmControl().reference_force) < 0.1
    assert old >= now + 1.5, (old, now)  # the old guarded move closed at 0.75 rad/s


def test_step_limit_bounds_free_fingers_by_closing_step_only():
    config = ArmControl()
    law = TouchLaw(4, closing_joints=[1, 2, 3], gains=config.touch, n_base=7, drive_base=True,
                   base_weight=config.touch_arm_weight, closing_max_step=0.08)
    forces = np.zeros(9)
    forces[0:3] = [0.0, 0.0, 5.0]  # fingertip 1 in contact, 2 and 3 free
    limits = law.step_limit({"sigma": forces})
    assert limits.shape == (11,)
    assert limits[2] == limits[3] == 0.08  # the free fingers' flexion joints
    assert limits[1] == limits[0] == config.touch.max_step  # finger 1 in contact, the spread
    assert np.all(limits[4:] == config.touch.max_step)  # the arm
    J = np.zeros((3, 11))
    J[0, 1] = J[1, 2] = J[2, 3] = 1.0  # each fingertip's force along its own flexion joint
    delta = control_basis.controller_increment(J, np.full(3, -100.0), 1.0, 0.0, limits, per_joint=True)
    assert delta[1:4] == pytest.approx([config.touch.max_step, 0.08, 0.08])
    # With every fingertip in contact the touch's own max_step bounds every joint, as before.
    forces[3:9] = [0.0, 0.0, 5.0, 0.0, 0.0, 5.0]
    assert np.all(np.asarray(law.step_limit({"sigma": forces})) == config.touch.max_step)


def test_closing_step_is_validated():
    bad = ControlConfig(arm=dataclasses.replace(ArmControl(), closing_max_step=0.0))
    with pytest.raises(ConfigError, match="control.arm.closing_max_step"):
        validate_control(bad)
