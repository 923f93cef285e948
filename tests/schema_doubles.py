"""Test doubles: small predicate-level worlds for SEARCHTRACK and REACHTOUCH.

These are NOT the robot. They encode, at the level of predicate symbols, how the
controllers of Fig. 2 respond to each action, with hidden variables (is the
stimulus in view, is the target within reach) drawn per execution. They exist so
that the learner can be unit-tested quickly; the real learning runs on the
simulated station (dexter_drake.diagrams.schema).
"""

from __future__ import annotations

import numpy as np

from dexter_drake.schema import REACHTOUCH, SEARCHTRACK


class SearchTrackWorldDouble:
    """(p_saccade p_track) under the three SEARCHTRACK actions.

    Args:
        p_visible: probability that the stimulus is in view at the start.
        p_appear: per-saccade probability that the stimulus comes into view.
        present: False models "no such object": it never appears.
    """

    def __init__(self, p_visible: float = 0.5, p_appear: float = 0.4, present: bool = True):
        self.p_visible, self.p_appear, self.present = p_visible, p_appear, present
        self.visible = False

    def reset(self, rng):
        self.visible = self.present and rng.random() < self.p_visible

    def sample(self, state, action, rng, dwell_timeout):
        name = SEARCHTRACK.actions[action].name
        sac, trk = state
        track_now = "0" if self.visible else "-"
        if name == "saccade":
            # Saccading alone moves the gaze; the stimulus may come into view, but p_track is X.
            if state != "0X":
                return "0X", 0.05
            if self.present and rng.random() < self.p_appear:
                self.visible = True
            return state, dwell_timeout
        if name == "track":
            if sac != "X" or trk == "X":
                return "X" + (trk if trk in "0-" else track_now), 0.05
            if trk == "0":
                return "X1", 1.0
            return state, dwell_timeout  # X-: nothing to track, nothing changes
        # saccade ◁ track: saccade runs in the null space of track.
        if sac != "0" or trk in "X1":
            return "0" + (trk if trk in "0-" else track_now), 0.05
        if trk == "-":
            if self.present and rng.random() < self.p_appear:
                self.visible = True
                return "00", 0.5
            return state, dwell_timeout
        return "01", 1.0


class ReachTouchWorldDouble:
    """(p_st p_reach p_touch) under the four REACHTOUCH actions.

    Args:
        p_visible: probability that the target is in view at the start.
        p_reachable: probability that the target is within reach.
        present: False models "no such object".
    """

    def __init__(self, p_visible: float = 0.5, p_reachable: float = 0.8, present: bool = True):
        self.p_visible, self.p_reachable, self.present = p_visible, p_reachable, present
        self.visible = self.reachable = False

    def reset(self, rng):
        self.visible = self.present and rng.random() < self.p_visible
        self.reachable = rng.random() < self.p_reachable

    def sample(self, state, action, rng, dwell_timeout):
        name = REACHTOUCH.actions[action].name
        st, reach, touch = state
        if name == "searchtrack":
            if st != "0" and st not in "1-":
                return "0XX", 0.05
            if st == "0":
                if not self.present:
                    return "-XX", 8.0
                self.visible = True
                return "1XX", 3.0
            return state, dwell_timeout
        if name == "touch":
            return ("XX-", 0.05) if state != "XX-" else (state, dwell_timeout)
        if name == "reach":
            if not self.visible:
                return ("X-X", 0.05) if state != "X-X" else (state, dwell_timeout)
            if reach != "0":
                return ("X0X", 0.05) if state != "X0X" else ("X1X", 2.0)
            return "X1X", 2.0
        # reach ◁ touch
        if not self.visible:
            return ("X--", 0.05) if state != "X--" else (state, dwell_timeout)
        if state in ("X0-",):
            return ("X00", 1.5) if self.reachable else ("X1-", 2.0)
        if state == "X00":
            return "X01", 0.5
        return "X0-", 0.05
