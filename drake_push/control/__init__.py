"""Push actions, the forward table and the free-space controllers
(hand-coded, geometric, learned), with a quasi-static rollout to compare them.

Pure numpy; imports no pydrake.
"""

from drake_push.control.actions import (
    Action,
    ActionSet,
    ForwardTable,
    build_forward_table,
    generate_actions,
)

__all__ = ["Action", "ActionSet", "ForwardTable", "build_forward_table", "generate_actions"]
