"""Colours of the views: one per filter (the same in every view), one per axis, the neutrals.

A filter is drawn in its own colour wherever it appears (lines, bands, dots); inside a
view that shows one filter's three axes (its Euler angles, say) the colour means the
axis instead: roll/x red, pitch/y green, yaw/z blue, as usual.
"""

from __future__ import annotations

from collections.abc import Sequence

RGB = tuple[int, int, int]

#: filter colours; a filter not listed gets the next of FALLBACK_COLORS (by drawing order)
FILTER_COLORS: dict[str, RGB] = {
    "sskf": (31, 119, 180),  # blue
    "ekf": (230, 85, 13),  # orange
    "ekf-cal": (148, 103, 189),  # purple: neither a filter's nor an axis's colour
}
FALLBACK_COLORS: tuple[RGB, ...] = ((140, 86, 75), (227, 119, 194), (188, 189, 34))
#: the colours in words, for view titles (a title is a legend that covers no data)
FILTER_COLOR_NAMES: dict[str, str] = {"sskf": "blue", "ekf": "orange", "ekf-cal": "purple"}
FALLBACK_COLOR_NAMES: tuple[str, ...] = ("brown", "pink", "olive")
#: roll/x red, pitch/y green, yaw/z blue
AXIS_COLORS: tuple[RGB, RGB, RGB] = ((214, 39, 40), (44, 160, 44), (31, 119, 180))
#: alpha of a filter's translucent ±1σ band
BAND_ALPHA: int = 110
#: alpha of dots (innovations, sensor errors): opaque and small; they are sparse enough
#: (toolkit.viz.decimation.DOT_BUCKETS) for the band under them to show
DOT_ALPHA: int = 255
#: chi-square bounds, closed forms, references
BOUND_COLOR: RGB = (90, 90, 90)
#: the closed-form sigma before a correction (lighter than P(+))
PRIOR_COLOR: RGB = (150, 150, 150)
#: the true value of a quantity a filter estimates (bias, calibration)
TRUTH_COLOR: RGB = (20, 20, 20)
REJECTED_COLOR: RGB = (200, 0, 0)
#: the translucent grey of eclipse / sun-sensor outage intervals
SHADE_RGBA: tuple[int, int, int, int] = (100, 100, 100, 70)
SUN_COLOR: RGB = (235, 170, 0)
SUN_HIDDEN_COLOR: RGB = (70, 70, 70)
EARTH_RGBA: tuple[int, int, int, int] = (70, 130, 200, 90)


def filter_color(name: str, index: int) -> RGB:
    """The RGB colour filter ``name`` (``index``-th in drawing order) is drawn in."""
    if name in FILTER_COLORS:
        return FILTER_COLORS[name]
    return FALLBACK_COLORS[index % len(FALLBACK_COLORS)]


def color_name(name: str, index: int) -> str:
    """The colour of filter ``name`` in words ("blue")."""
    if name in FILTER_COLOR_NAMES:
        return FILTER_COLOR_NAMES[name]
    return FALLBACK_COLOR_NAMES[index % len(FALLBACK_COLOR_NAMES)]


def lighter(rgb: Sequence[int], f: float = 0.45) -> RGB:
    """``rgb`` moved the fraction ``f`` towards white."""
    r, g, b = (int(round(c + (255 - c) * f)) for c in rgb[:3])
    return (r, g, b)


__all__ = [
    "AXIS_COLORS",
    "BAND_ALPHA",
    "BOUND_COLOR",
    "DOT_ALPHA",
    "FILTER_COLORS",
    "REJECTED_COLOR",
    "SHADE_RGBA",
    "TRUTH_COLOR",
    "color_name",
    "filter_color",
    "lighter",
]
