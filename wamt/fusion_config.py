"""The ``[merge]`` table of a rig: which strategy a node uses, and how strategy ``wamt`` is set up.

=================================  ===============================================================
key                                meaning
=================================  ===============================================================
``merge.strategy``                 "wamt" (default) or "paper"
``[merge.wamt]``                   the parts of strategy ``wamt`` (see :mod:`wamt.fusion`); each
                                   key of :class:`wamt.fusion.FusionSettings`, e.g.
                                   ``unmirror = false``, ``filter = "one-euro"``,
                                   ``kalman_acceleration_m_s2 = 5.0``
=================================  ===============================================================
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from .fusion import FusionSettings
from .merge import STRATEGIES, Strategy, strategy
from .temporal import FILTERS
from .validate import Key, boolean, choice, number, table

__all__ = ["MergeConfig", "parse_merge", "DEFAULT_STRATEGY"]

DEFAULT_STRATEGY = "wamt"


@dataclass(frozen=True)
class MergeConfig:
    """A node's merge: the strategy's name and the settings of strategy ``wamt``."""

    strategy: str = DEFAULT_STRATEGY
    fusion: FusionSettings = field(default_factory=FusionSettings)

    def make(self, name: str | None = None, reference: frozenset[str] = frozenset()) -> Strategy:
        """A new strategy: the configured one, or ``name``; ``wamt`` with these settings, refining the
        calibration of other cells against the ``reference`` cells."""
        return strategy(name or self.strategy, self.fusion, reference)


def parse_merge(raw: Any, key: Key) -> MergeConfig:
    section = table(raw, key, ("strategy", "wamt"))
    name = choice(section.get("strategy", DEFAULT_STRATEGY), key / "strategy", "merge strategy",
                  tuple(STRATEGIES))
    wamt_key = key / "wamt"
    fields = {f.name: f for f in dataclasses.fields(FusionSettings)}
    given = table(section.get("wamt", {}), wamt_key, tuple(fields))
    values: dict[str, Any] = {}
    for name_, value in given.items():
        default = fields[name_].default
        if isinstance(default, bool):
            values[name_] = boolean(value, wamt_key / name_)
        elif isinstance(default, str):
            values[name_] = choice(value, wamt_key / name_, "filter", FILTERS)
        else:
            values[name_] = number(value, wamt_key / name_, "a number >= 0", lambda x: x >= 0)
    return MergeConfig(name, FusionSettings(**values))
