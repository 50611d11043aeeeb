"""The decision (the paper's Figure 2): a trained policy searches toward a task in a virtual copy of the
warehouse, and the task it reaches is the one to take (``selector``); ``search`` stops a search caught in a loop."""

from wh_rl.decision.search import first_reached
from wh_rl.decision.selector import TaskSelector, select_task

__all__ = ["first_reached", "TaskSelector", "select_task"]
