"""The filters the engine runs, by name: the one list flags, tables and views use.

Adding a filter: write its module (hooks, params, a :class:`~toolkit.estimators.runner.FilterSpec`)
and list its spec here.
"""

from __future__ import annotations

from toolkit.config import FilterConfig
from toolkit.errors import ConfigError
from toolkit.estimators.ekf import EKF
from toolkit.estimators.ekf_cal import EKF_CAL
from toolkit.estimators.runner import FilterSpec, run_filter
from toolkit.estimators.sskf import SSKF
from toolkit.estimators.types import FilterInputs, FilterOutput

#: every filter, in drawing order
FILTERS: dict[str, FilterSpec] = {s.name: s for s in (SSKF, EKF, EKF_CAL)}
#: what replay runs when no --filters flag is given
DEFAULT_FILTERS: tuple[str, ...] = ("sskf", "ekf")


def spec(name: str) -> FilterSpec:
    """The filter called ``name``; ConfigError listing the names otherwise."""
    try:
        return FILTERS[name]
    except KeyError:
        raise ConfigError(
            f"--filters: unknown filter '{name}'; choose from {', '.join(FILTERS)}"
        ) from None


def label(name: str) -> str:
    """The one display name of a filter (tables, legends, titles)."""
    return FILTERS[name].label if name in FILTERS else name


def run_filters(
    inputs: FilterInputs, cfg: FilterConfig, names: tuple[str, ...]
) -> dict[str, FilterOutput]:
    """Run the named filters on the same inputs (each from its initial state)."""
    specs = [spec(n) for n in names]
    return {s.name: run_filter(s, inputs, cfg)[0] for s in specs}


__all__ = ["DEFAULT_FILTERS", "FILTERS", "label", "run_filters", "spec"]
