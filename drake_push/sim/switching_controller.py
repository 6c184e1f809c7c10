"""The switching controller system: picks a controller by the sensed local
context and the current segment, and emits the next push."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from drake_push.control.actions import Action
from drake_push.control.controllers import Controller
from drake_push.planning.types import Segment
from drake_push.sim.context_sensor import context_code
from drake_push.sim.planner_system import align_angle

#: Random stream of the controllers' own choices.
CONTROLLER_STREAM = 4


@dataclass(frozen=True)
class PushCommand:
    """What the switching controller asks the executor to do.

    Attributes:
        action: the push, in the part frame (``None``: nothing to do).
        pose_estimate: the estimate it was chosen for (angle aligned to the
            segment); the executor places the pusher by it.
        controller: the name of the controller that chose it.
        context: the local context code it was chosen in.
    """

    def __deepcopy__(self, memo: dict):
        # Immutable: Drake copies abstract state on every update; sharing is safe.
        return self

    action: Action | None
    pose_estimate: tuple[float, float, float]
    controller: str = ""
    context: int = 0


class SwitchingController(LeafSystem):
    """Chooses a controller by local context and emits its push.

    ``rules`` maps a context code (:func:`context_code`) to the name of a
    controller in ``controllers``; contexts without a rule use ``default``.
    In free space all contexts share one controller; the local-context
    method gives each context its own.

    Ports:
        input ``estimated_pose``: ``(x, y, theta)``.
        input ``segment``: the planner's current :class:`Segment` (abstract).
        input ``context``: the local context bits.
        output ``push_command``: a :class:`PushCommand` (abstract), computed
            when the executor asks for it (pull-driven).

    State: none. The controllers are stateless (``act(estimate, segment,
    rng)``); their randomness comes from ``default_rng([seed, 4, k])`` with
    ``k`` the time in steps of ``period``, so a command is a pure function of
    its inputs and the time.
    """

    def __init__(
        self,
        controllers: Mapping[str, Controller],
        default: str,
        seed: int,
        rules: Mapping[int, str] | None = None,
        period: float = 0.05,
        context_size: int = 6,
    ):
        super().__init__()
        if default not in controllers:
            raise ValueError(f"default controller {default!r} is not among {sorted(controllers)}")
        self._controllers = dict(controllers)
        self._default = default
        self._rules = dict(rules or {})
        self._seed = int(seed)
        self._period = float(period)
        self.estimated_pose_input = self.DeclareVectorInputPort("estimated_pose", 3)
        self.segment_input = self.DeclareAbstractInputPort(
            "segment", AbstractValue.Make(Segment((0.0,) * 3, (0.0,) * 3))
        )
        self.context_input = self.DeclareVectorInputPort("context", context_size)
        self.push_command_output = self.DeclareAbstractOutputPort(
            "push_command",
            lambda: AbstractValue.Make(PushCommand(None, (0.0, 0.0, 0.0))),
            self._calc_command,
            prerequisites_of_calc={
                self.time_ticket(),
                self.estimated_pose_input.ticket(),
                self.segment_input.ticket(),
                self.context_input.ticket(),
            },
        )

    @property
    def controller_names(self) -> tuple[str, ...]:
        return tuple(self._controllers)

    def choose(self, context_bits: np.ndarray) -> str:
        """The controller's name for a context."""
        return self._rules.get(context_code(context_bits), self._default)

    def command(
        self, estimate: np.ndarray, segment: Segment, context_bits: np.ndarray, time: float
    ) -> PushCommand:
        """The command for these inputs (what the output port holds)."""
        name = self.choose(context_bits)
        pose = align_angle(estimate, segment.start[2])
        rng = np.random.default_rng(
            [self._seed, CONTROLLER_STREAM, int(round(time / self._period))]
        )
        action = self._controllers[name].act(pose, segment, rng)
        return PushCommand(action, tuple(map(float, pose)), name, context_code(context_bits))

    def _calc_command(self, context, output) -> None:
        output.set_value(
            self.command(
                self.estimated_pose_input.Eval(context),
                self.segment_input.Eval(context),
                self.context_input.Eval(context),
                context.get_time(),
            )
        )
