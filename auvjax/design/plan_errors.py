"""The planner's input errors: messages that name a setting by its field, relabelled by callers.

A library caller sets ``InputGrid.knot_dt`` or ``Tank.margin``; the command line's user sets
``--knot-dt`` or ``--tank-margin``. A :class:`PlanInputError` is written once, with the
settings it names in braces (``"{knot_dt} 0.3 s does not divide ..."``): its text names the
fields (``knot_dt 0.3 s ...``), and :meth:`PlanInputError.render` names them as a caller asks
(``auvjax plan`` passes its flags, :data:`auvjax.commands.plan.PLAN_FLAGS`).
"""

from __future__ import annotations

import re
from collections.abc import Mapping

from auvjax.errors import UserError

__all__ = ["FIELDS", "PlanInputError"]

# The settings a message may name: the fields of Tank, InputGrid, ExperimentModel and
# PlanSettings (``depth_range`` also for parse_tank's ``depth``, ``tank`` for its size).
FIELDS = ("tank", "margin", "depth_range", "start", "knot_dt", "duration", "vmax", "rest",
          "suite", "criterion", "runs", "starts", "iterations", "rest_tolerance",
          "attitude_limit_deg", "robust", "spread")
_NAMED = re.compile(r"\{(" + "|".join(FIELDS) + r")\}")


class PlanInputError(UserError):
    """A planning input refused; ``template`` names the settings as ``{field}``."""

    def __init__(self, template: str):
        self.template = template
        super().__init__(self.render())

    def render(self, labels: Mapping[str, str] | None = None) -> str:
        """The message with every ``{field}`` as ``labels[field]`` (the field's own name where
        ``labels`` has none)."""
        labels = labels or {}
        return _NAMED.sub(lambda m: labels.get(m.group(1), m.group(1)), self.template)
