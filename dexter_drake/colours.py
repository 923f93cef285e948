"""The colour classes of the paper's scenes: how each renders and how it is segmented.

The paper's visual feedback signals respond to "hue-, saturation-, or
intensity-space" features (Fig. 2). Each colour class has a diffuse RGBA used by
the SDF/scene (so the rendered image carries it) and an HSV band used by
perception to segment it. The robot itself is grey (saturation below every band),
so it never matches a colour class.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class ColourClass:
    """A segmentable colour.

    Attributes:
        name: the name used in scenarios and behaviours, e.g. "red".
        rgba: diffuse colour for rendering, each channel in [0, 1].
        hue_range_deg: accepted hue band [lo, hi] in degrees; lo > hi wraps
            through 0 (red).
        min_saturation: minimum HSV saturation in [0, 1].
        min_value: minimum HSV value (intensity) in [0, 1].
    """

    name: str
    rgba: tuple[float, float, float, float]
    hue_range_deg: tuple[float, float]
    min_saturation: float = 0.45
    min_value: float = 0.15


COLOURS: dict[str, ColourClass] = {
    c.name: c
    for c in (
        ColourClass("red", (0.85, 0.08, 0.08, 1.0), (340.0, 15.0)),
        ColourClass("yellow", (0.92, 0.80, 0.08, 1.0), (40.0, 70.0)),
        ColourClass("green", (0.12, 0.55, 0.16, 1.0), (95.0, 150.0)),
        ColourClass("blue", (0.08, 0.22, 0.88, 1.0), (205.0, 245.0)),
        # The many-objects scene's further balls (hues 27, 86, 184, 274 and 315 deg),
        # each band a few tens of degrees wide and clear of its neighbours'.
        ColourClass("orange", (0.95, 0.45, 0.05, 1.0), (19.0, 35.0)),
        ColourClass("lime", (0.55, 0.92, 0.08, 1.0), (77.0, 92.0)),
        ColourClass("cyan", (0.08, 0.80, 0.85, 1.0), (172.0, 196.0)),
        ColourClass("purple", (0.55, 0.10, 0.90, 1.0), (258.0, 290.0)),
        ColourClass("magenta", (0.90, 0.10, 0.70, 1.0), (300.0, 332.0)),
    )
}

# Colours of the robot and the room: unsaturated, so no colour class matches.
ROBOT_RGBA = (0.55, 0.55, 0.58, 1.0)
FLOOR_RGBA = (0.75, 0.74, 0.72, 1.0)


def colour(name: str) -> ColourClass:
    """Looks up a colour class; raises KeyError naming the known colours."""
    try:
        return COLOURS[name]
    except KeyError:
        raise KeyError(f"unknown colour {name!r}; known colours: {', '.join(sorted(COLOURS))}") from None
