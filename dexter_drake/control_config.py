"""The control basis's numbers: one typed configuration, the scenario's `control:` block.

Every rate, offset, gain, grid, stiffness and threshold of the control layer
lives here, once. The head layer (saccade, track, SEARCHTRACK's composite, the
head's reference) reads `ControlConfig.head`, a limb layer (reach, touch,
REACHTOUCH's composite, the arm's and hand's references) reads
`ControlConfig.arm`. The builders in `dexter_drake.diagrams.control` take these
and nothing else, and the schema station, the exploration diagram, the
controlled station and the stability analysis all call those builders, so the
loops `dexter-drake stability` certifies are the loops the experiments run.

Loaded with the scenario by the same typed-YAML loader (`typed_yaml.load_typed`)
and checked by `validate` with the same error rules (`ConfigError` naming the
file and the dotted field). Units: seconds, radians, metres, newtons; phi in
its controller's units (saccade rad^2, track px^2, reach m^2, touch N^2).
Why each value is what it is: docs/control_basis.md.
"""

# No `from __future__ import annotations`: Drake's typed YAML loader reads
# dataclass field types at run time.
import dataclasses
import math
import typing

from dexter_drake import potentials
from dexter_drake.errors import ConfigError
from dexter_drake.predicate import QuiescenceConfig


@dataclasses.dataclass
class Gains:
    """How a controller descends its potential, delta_tau = -kappa J# grad phi.

    Attributes:
        gain: kappa, fraction of the Gauss-Newton step per control period.
        damping: lambda of the damped pseudo-inverse, in units of J.
        max_step: largest joint increment per control period, rad (None: unbounded).
        per_joint: saturate each joint separately (touch: the fingers are
            decoupled) rather than scaling the whole increment.
    """

    gain: float = 0.1
    damping: float = 0.01
    max_step: typing.Optional[float] = None
    per_joint: bool = False


@dataclasses.dataclass
class Quiescence:
    """A controller predicate's quiescence detector (`predicate.QuiescenceConfig`).

    Attributes:
        epsilon: |phi-dot| threshold, phi units per s.
        filter_time_constant: low-pass filter on phi-dot, s.
        hold: |phi-dot| <= epsilon this long before the predicate is 1, s.
        release: above epsilon this long before a 1 falls back to 0, s.
    """

    epsilon: float = 1.0
    filter_time_constant: float = 0.1
    hold: float = 0.3
    release: float = 0.2


@dataclasses.dataclass
class SaccadeGrid:
    """The gaze directions the saccade chooses from (`potentials.SaccadeGrid`), rad."""

    pan_range: typing.List[float] = dataclasses.field(default_factory=lambda: [-0.9, 0.9])
    tilt_range: typing.List[float] = dataclasses.field(default_factory=lambda: [-0.6, 0.1])
    cells: typing.List[int] = dataclasses.field(default_factory=lambda: [5, 3])


@dataclasses.dataclass
class HeadControl:
    """The head layer: SEARCHTRACK = saccade ◁ track on pan, tilt and both vergences.

    Attributes:
        period: control period of saccade, track, their predicates and the
            head's reference, s (`control.head.period`).
        offset: their event offset after each period start, s.
        perception_offset: offset of the stereo perception's update after
            each camera sample, s (it runs at the camera rate).
        track, saccade: the controllers' gains.
        track_nominal_depth: where track places a target seen by one camera
            without triangulation, m along its ray.
        saccade_arrive: gaze within this of the target counts a visit, rad.
        saccade_grid: the saccade's gaze grid.
        nullspace_damping: damping of the composite's null-space projector,
            px/rad. Track's 4 x 4 image Jacobian is exactly rank 3 wherever both
            cameras fixate the target (pan and the eyes' conjugate turn are
            redundant), so 1e-6 leaves J J^T + lambda^2 I numerically singular
            against singular values of ~250 px/rad; 1e-3 keeps it well
            conditioned and leaks only (1e-3 / 250)^2 into the task.
        composition_ratio: |N delta_inf| <= ratio |delta_sup|.
        max_lead: how far the head's reference may lead its measured position, rad.
        track_predicate, saccade_predicate: the predicates' detectors.
    """

    period: float = 0.04
    offset: float = 0.0
    perception_offset: float = 0.0
    track: Gains = dataclasses.field(default_factory=lambda: Gains(0.13, 20.0, 0.1))
    saccade: Gains = dataclasses.field(default_factory=lambda: Gains(0.13, 1e-3, 0.15))
    track_nominal_depth: float = 1.0
    saccade_arrive: float = 0.03
    saccade_grid: SaccadeGrid = dataclasses.field(default_factory=SaccadeGrid)
    nullspace_damping: float = 1e-3
    composition_ratio: float = 1.0
    max_lead: float = 0.3
    track_predicate: Quiescence = dataclasses.field(default_factory=lambda: Quiescence(30.0, 0.15, 0.3, 0.2))
    saccade_predicate: Quiescence = dataclasses.field(default_factory=lambda: Quiescence(2e-3, 0.15, 0.3, 0.2))


@dataclasses.dataclass
class Approach:
    """REACHTOUCH's reach reference (`systems.schema_policy.ApproachReference`).

    Attributes:
        offset: height of the reference above the target when over it, m.
        slope: rise per metre of horizontal distance from the target.
        rise: the largest extra rise, m.
        latch: horizontal distance under which the reference is held, m.
        top: aim at the object's top (its estimated radius above x).
        reach_radius: an arm's reach from its shoulder centre, m.
    """

    offset: float = 0.0
    slope: float = 1.0
    rise: float = 0.15
    latch: float = 0.06
    top: bool = True
    reach_radius: float = 0.95


@dataclasses.dataclass
class ArmControl:
    """A limb layer: REACHTOUCH = reach ◁ touch on one arm and its hand.

    Attributes:
        period: control period of reach, touch, their predicates and the
            arm's and hand's references, s (`control.arm.period`).
        offset: their event offset, s.
        reach, touch: the controllers' gains.
        composition_ratio: the reach (inferior) is bounded to this fraction
            of the touch's increment once the touch is defined.
        touch_moves_arm: the touch regulates the fingertip forces through
            hand and arm (a weighted pseudo-inverse), not the fingers alone.
        touch_arm_weight: the arm joints' weight in that increment (fingers 1).
        reference_force: the force each fingertip presses with, N.
        contact_threshold: |f| above which a fingertip is in contact, N.
        contact_stiffness: the touch's estimate of the fingertip contact, N/m.
        closing_lever: guarded-move sensitivity of a free fingertip, m.
        closing_max_step: largest increment per control period of the flexion
            joint of a finger not in contact (its guarded move), rad; the
            touch's `max_step` bounds every other joint.
        arm_max_lead, hand_max_lead: how far the references may lead the
            measured positions, rad (the hand's PD is soft: pressing needs lead).
        approach: the reach's reference.
        reach_predicate, touch_predicate: the predicates' detectors.
    """

    period: float = 0.04
    offset: float = 0.0
    reach: Gains = dataclasses.field(default_factory=lambda: Gains(0.15, 0.03, 0.03))
    touch: Gains = dataclasses.field(default_factory=lambda: Gains(0.08, 0.5, 0.03, True))
    composition_ratio: float = 0.0
    touch_moves_arm: bool = True
    touch_arm_weight: float = 0.05
    reference_force: float = 2.0
    contact_threshold: float = 0.3
    contact_stiffness: float = 5000.0
    closing_lever: float = 0.001
    closing_max_step: float = 0.08
    arm_max_lead: float = 0.3
    hand_max_lead: float = 0.6
    approach: Approach = dataclasses.field(default_factory=Approach)
    reach_predicate: Quiescence = dataclasses.field(default_factory=lambda: Quiescence(1.5e-4, 0.1, 0.3, 0.2))
    touch_predicate: Quiescence = dataclasses.field(default_factory=lambda: Quiescence(0.2, 0.1, 0.3, 0.2))


@dataclasses.dataclass
class ControlConfig:
    """The scenario's `control:` block: the head layer and the limb layers."""

    head: HeadControl = dataclasses.field(default_factory=HeadControl)
    arm: ArmControl = dataclasses.field(default_factory=ArmControl)


def validate_control(control: ControlConfig, file: str = "<scenario>", at: str = "control") -> ControlConfig:
    """Checks the meaning of a loaded control block; raises ConfigError naming the field."""

    def fail(field: str, reason: str):
        raise ConfigError(file, f"{at}.{field}", reason)

    def gains(field: str, g: Gains):
        if not 0.0 < g.gain < 2.0:
            fail(f"{field}.gain", f"must be in (0, 2) (a Gauss-Newton fraction), got {g.gain}")
        if g.damping < 0.0:
            fail(f"{field}.damping", f"must be >= 0, got {g.damping}")
        if g.max_step is not None and not g.max_step > 0.0:
            fail(f"{field}.max_step", f"must be > 0 rad (or omitted), got {g.max_step}")

    def quiescence(field: str, q: Quiescence):
        if not q.epsilon > 0.0:
            fail(f"{field}.epsilon", f"must be > 0, got {q.epsilon}")
        for name in ("filter_time_constant", "hold", "release"):
            if getattr(q, name) < 0.0:
                fail(f"{field}.{name}", f"must be >= 0 s, got {getattr(q, name)}")

    def rate(layer: str, period: float, offset: float):
        if not period > 0.0:
            fail(f"{layer}.period", f"must be > 0 s, got {period}")
        if not 0.0 <= offset < period:
            fail(f"{layer}.offset", f"must be in [0, period) s, got {offset}")

    h, a = control.head, control.arm
    rate("head", h.period, h.offset)
    if h.perception_offset < 0.0:
        fail("head.perception_offset", f"must be >= 0 s, got {h.perception_offset}")
    gains("head.track", h.track)
    gains("head.saccade", h.saccade)
    grid = h.saccade_grid
    for name in ("pan_range", "tilt_range"):
        r = getattr(grid, name)
        if len(r) != 2 or not r[0] < r[1]:
            fail(f"head.saccade_grid.{name}", f"must be [lo, hi] with lo < hi (rad), got {list(r)}")
    if len(grid.cells) != 2 or min(grid.cells) < 1:
        fail("head.saccade_grid.cells", f"must be [pan cells, tilt cells] >= 1, got {list(grid.cells)}")
    for name in ("track_nominal_depth", "saccade_arrive", "max_lead"):
        if not getattr(h, name) > 0.0:
            fail(f"head.{name}", f"must be > 0, got {getattr(h, name)}")
    for name in ("nullspace_damping", "composition_ratio"):
        if getattr(h, name) < 0.0:
            fail(f"head.{name}", f"must be >= 0, got {getattr(h, name)}")
    quiescence("head.track_predicate", h.track_predicate)
    quiescence("head.saccade_predicate", h.saccade_predicate)

    rate("arm", a.period, a.offset)
    gains("arm.reach", a.reach)
    gains("arm.touch", a.touch)
    if a.composition_ratio < 0.0:
        fail("arm.composition_ratio", f"must be >= 0, got {a.composition_ratio}")
    for name in ("touch_arm_weight", "reference_force", "contact_stiffness", "closing_lever",
                 "closing_max_step", "arm_max_lead", "hand_max_lead"):
        if not getattr(a, name) > 0.0:
            fail(f"arm.{name}", f"must be > 0, got {getattr(a, name)}")
    if not 0.0 <= a.contact_threshold < a.reference_force:
        fail("arm.contact_threshold", f"must be in [0, reference_force) N, got {a.contact_threshold}")
    ap = a.approach
    for name in ("offset", "slope", "rise", "latch"):
        if not math.isfinite(getattr(ap, name)) or getattr(ap, name) < 0.0:
            fail(f"arm.approach.{name}", f"must be >= 0, got {getattr(ap, name)}")
    if not ap.reach_radius > 0.0:
        fail("arm.approach.reach_radius", f"must be > 0 m, got {ap.reach_radius}")
    quiescence("arm.reach_predicate", a.reach_predicate)
    quiescence("arm.touch_predicate", a.touch_predicate)
    return control


def quiescence_config(q: Quiescence) -> QuiescenceConfig:
    """The predicate detector's parameters (`predicate.QuiescenceConfig`) of a config entry."""
    return QuiescenceConfig(q.epsilon, q.filter_time_constant, q.hold, q.release)


def saccade_grid(grid: SaccadeGrid) -> potentials.SaccadeGrid:
    """The saccade potential's grid (`potentials.SaccadeGrid`) of a config entry."""
    return potentials.SaccadeGrid(tuple(grid.pan_range), tuple(grid.tilt_range), tuple(grid.cells))


def touch_parameters(arm: ArmControl, servo_stiffness: float | None,
                     base_servo_stiffness: tuple[float, ...] | None = None) -> potentials.TouchParameters:
    """Touch's contact parameters: the config's, with the servo stiffness of the hand's PD
    (N m/rad) and, for a touch that moves the arm, of each arm joint (see TouchParameters)."""
    return potentials.TouchParameters(
        reference_force=arm.reference_force, contact_threshold=arm.contact_threshold,
        stiffness=arm.contact_stiffness, closing_lever=arm.closing_lever,
        servo_stiffness=servo_stiffness, base_servo_stiffness=base_servo_stiffness)
