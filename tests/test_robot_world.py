"""The robot world's action cycle (pure state machine) and its sigma systems."""

from __future__ import annotations

import numpy as np
import pytest

from dexter_drake import perception as P
from dexter_drake import robot_world as W

B = W.Behaviours(("REACHTOUCH(red)", "REACHTOUCH(blue)", "SEARCHTRACK(green)"))
PARAMS = W.WorldParams(settle=0.5, noop_duration=0.3, limits=(("REACHTOUCH", 4.0), ("SEARCHTRACK", 2.0)),
                       slack=1.0)
IDLE_RUN = [W.RunView(0, False, False, 0.0)] * len(B.schemas)


def _rows(red=(0.5, 0.2, 0.79), blue=None, green=(160.0, 120.0)):
    blobs, stereos = {}, {}
    for c, p in (("red", red), ("blue", blue)):
        s = np.zeros(P.STEREO_SIZE)
        if p is not None:
            s[P.STEREO_FOUND] = 1.0
            s[P.STEREO_X] = p
            s[P.STEREO_VOLUME] = 2.7e-4
        stereos[c] = s
        blobs[c] = np.zeros(P.BLOB_SIZE)
    g = np.zeros(P.BLOB_SIZE)
    if green is not None:
        g[P.BLOB_FOUND], g[P.BLOB_U], g[P.BLOB_V], g[P.BLOB_AREA] = 1.0, green[0], green[1], 5000.0
    blobs["green"], stereos["green"] = g, np.zeros(P.STEREO_SIZE)
    return W.sigma_rows(B, blobs, stereos)


def _step(s, t, request=(np.nan, np.nan), rows=None, applied=-1, runs=None):
    new = W.world_step(B, PARAMS, s, t, request, _rows() if rows is None else rows, applied, runs or IDLE_RUN)
    return s if new is None else new


def _ready():
    """The world after the trial's first scene has been applied and has settled."""
    s = W.initial_state(B)
    s = _step(s, 0.0, applied=0)
    return _step(s, 0.5, applied=0)


def test_start_waits_for_the_scene_then_settles():
    dut = W.initial_state(B)
    assert dut.phase == W.Phase.SCENE and W.commands(B, dut).scene_request == 0
    assert W.world_step(B, PARAMS, dut, 0.2, (0, 0), _rows(), -1, IDLE_RUN) is None  # not applied yet
    dut = _step(dut, 0.2, applied=0)
    assert dut.phase == W.Phase.SETTLE
    assert _step(dut, 0.6, applied=0).phase == W.Phase.SETTLE  # 0.4 s < settle
    dut = _step(dut, 0.7, applied=0)
    assert dut.phase == W.Phase.IDLE
    assert dut.outcome.request_id == -1 and dut.outcome.defined == (True, False, True)


def test_features_are_sigma_immediately_before_the_start():
    s = _ready()
    before = _rows(red=(0.45, 0.1, 0.79))
    dut = _step(s, 1.0, request=(0, 0), rows=before, applied=0)
    assert dut.phase == W.Phase.RUNNING
    np.testing.assert_allclose(dut.features, [0.45, 0.1, 0.79, 0, 0, 0, 2.7e-4])
    c = W.commands(B, dut)
    assert c.run == (1.0, 0.0) and c.colour == B.colours.index("red")
    # Sigma changing while the schema runs does not change f.
    moved = _step(dut, 1.5, request=(0, 0), rows=_rows(red=(0.6, 0.0, 0.79)), applied=0)
    assert moved.features == dut.features


def test_outcome_after_the_schema_ends_and_the_next_scene():
    s = _step(_ready(), 1.0, request=(0, 0), applied=0)
    other = [W.RunView(7, False, True, 1.0), W.RunView(0, False, False, 0.0)]  # an older execution
    assert W.world_step(B, PARAMS, s, 2.0, (0, 0), _rows(), 0, other) is None
    done = [W.RunView(1, False, True, 1.0), W.RunView(0, False, False, 0.0)]
    dut = _step(s, 2.0, request=(0, 0), applied=0, runs=done)
    assert dut.phase == W.Phase.SCENE and dut.success and W.commands(B, dut).run == (0.0, 0.0)
    assert W.commands(B, dut).scene_request == 1
    dut = _step(dut, 2.1, request=(0, 0), applied=1)
    after = _rows(red=(0.55, 0.25, 0.79), blue=(0.5, -0.2, 0.79))
    dut = _step(dut, 2.6, request=(0, 0), rows=after, applied=1)
    assert dut.phase == W.Phase.IDLE
    o = dut.outcome
    assert (o.request_id, o.action, o.success) == (0, 0, True)
    assert o.defined == (True, True, True)
    np.testing.assert_allclose(o.context[1, :3], [0.5, -0.2, 0.79])
    assert np.isnan(o.context[2, 5:]).all()  # SEARCHTRACK has 5 features


def test_failure_without_mmi_reward_and_timeout():
    s = _step(_ready(), 1.0, request=(0, 1), applied=0)
    no_reward = [W.RunView(1, False, True, 0.0), W.RunView(0, False, False, 0.0)]
    assert not _step(s, 2.0, request=(0, 1), applied=0, runs=no_reward).success
    running = [W.RunView(1, True, False, 0.0), W.RunView(0, False, False, 0.0)]
    assert _step(s, 5.9, request=(0, 1), applied=0, runs=running).phase == W.Phase.RUNNING
    dut = _step(s, 6.1, request=(0, 1), applied=0, runs=running)  # 5.1 s > limit 4 + slack 1
    assert dut.phase == W.Phase.SCENE and not dut.success


def test_noop_lets_time_pass_at_rest():
    s = _ready()
    dut = _step(s, 1.0, request=(0, B.noop), applied=0)
    assert dut.phase == W.Phase.NOOP and W.commands(B, dut).run == (0.0, 0.0)
    assert _step(dut, 1.2, request=(0, B.noop), applied=0).phase == W.Phase.NOOP
    dut = _step(dut, 1.3, request=(0, B.noop), applied=0)
    assert dut.phase == W.Phase.SCENE and not dut.success and dut.features == ()


def test_absent_stimulus_runs_but_measures_nothing():
    dut = _step(_ready(), 1.0, request=(0, 1), rows=_rows(blue=None), applied=0)
    assert dut.phase == W.Phase.RUNNING and dut.features == ()
    assert W.commands(B, dut).run == (1.0, 0.0)


def test_stale_and_bad_requests_are_ignored():
    s = _ready()
    for request in ((-1, 0), (0, 9), (np.nan, 0), (0, -1)):
        assert W.world_step(B, PARAMS, s, 1.0, request, _rows(), 0, IDLE_RUN) is None


def test_nan_sigma_reads_undefined():
    rows = _rows()
    rows[0, 2] = np.nan
    defined, context = W.perceived(B, rows)
    assert defined[0] is False and np.isnan(context[0]).all()
    blob = np.zeros(P.BLOB_SIZE)
    stereo = np.zeros(P.STEREO_SIZE)
    stereo[P.STEREO_FOUND] = 1.0
    stereo[P.STEREO_X] = [np.nan, 0.0, 0.0]
    assert W.behaviour_features("REACHTOUCH", blob, stereo) is None


def test_execution_numbers_never_collide_with_sub_schema_numbers():
    from dexter_drake.schema_learning import SUB_EPISODE_STRIDE

    assert W.execution_number(0) == 1
    assert W.execution_number(SUB_EPISODE_STRIDE - 2) < SUB_EPISODE_STRIDE


def test_sigma_selector_and_rows_systems():
    from dexter_drake.systems.robot_world import SigmaRows, SigmaSelector

    dut = SigmaSelector(("red", "blue"))
    ctx = dut.CreateDefaultContext()
    red = np.arange(P.STEREO_SIZE, dtype=float)
    blue = np.full(P.STEREO_SIZE, np.nan)
    for c, v in (("red", red), ("blue", blue)):
        dut.GetInputPort(f"{c}_stereo").FixValue(ctx, v)
        dut.GetInputPort(f"{c}_left_blob").FixValue(ctx, np.zeros(P.BLOB_SIZE))
        dut.GetInputPort(f"{c}_right_blob").FixValue(ctx, np.zeros(P.BLOB_SIZE))
    dut.GetInputPort("colour_index").FixValue(ctx, [0.0])
    np.testing.assert_array_equal(dut.GetOutputPort("stereo").Eval(ctx), red)
    dut.GetInputPort("colour_index").FixValue(ctx, [1.0])
    np.testing.assert_array_equal(dut.GetOutputPort("stereo").Eval(ctx), np.zeros(P.STEREO_SIZE))
    dut.GetInputPort("colour_index").FixValue(ctx, [np.nan])
    np.testing.assert_array_equal(dut.GetOutputPort("stereo").Eval(ctx), red)

    b = W.Behaviours(("REACHTOUCH(red)",))
    rows = SigmaRows(b)
    rctx = rows.CreateDefaultContext()
    s = np.zeros(P.STEREO_SIZE)
    s[P.STEREO_FOUND], s[P.STEREO_X] = 1.0, [0.5, 0.1, 0.8]
    rows.GetInputPort("red_stereo").FixValue(rctx, s)
    rows.GetInputPort("red_left_blob").FixValue(rctx, np.zeros(P.BLOB_SIZE))
    out = rows.GetOutputPort("sigma_rows").Eval(rctx)
    np.testing.assert_allclose(out[:4], [1.0, 0.5, 0.1, 0.8])
    assert np.all(np.isfinite(out))


def test_robot_world_system_ports():
    from dexter_drake.systems.robot_world import RobotWorld

    dut = RobotWorld(B, PARAMS)
    ctx = dut.CreateDefaultContext()
    assert dut.GetOutputPort("scene_request").Eval(ctx)[0] == 0.0
    assert dut.GetOutputPort("phase").Eval(ctx)[0] == float(W.Phase.SCENE)
    assert dut.GetOutputPort("action_outcome").Eval(ctx).request_id == -1
    for s in B.schemas:
        assert dut.run_port(s).Eval(ctx)[0] == 0.0
