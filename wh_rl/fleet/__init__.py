"""The fleet: a shift of several vehicles as a SimPy simulation (``shift``) on a site (``site``), with its tasks,
the traffic of vehicles that block each other, the dispatching rules (``rules``, ``learned``; ``factory``: the
one a config names), the full-information reference (``hindsight``), the figures and reports of a shift, and
its trace. ``python -m wh_rl.simulate`` runs it."""

from wh_rl.fleet.factory import make_rule
from wh_rl.fleet.metrics import replication_metrics, summarize
from wh_rl.fleet.rules import AssignmentRule, Choice
from wh_rl.fleet.shift import Delivery, ShiftRecord, run_shift, start_shift
from wh_rl.fleet.site import Site, build_site
from wh_rl.fleet.tasks import Task, draw_tasks, read_tasks_csv
from wh_rl.fleet.traffic import Traffic

__all__ = ["replication_metrics", "summarize", "AssignmentRule", "Choice", "make_rule", "Delivery", "ShiftRecord",
           "run_shift", "start_shift", "Site", "build_site", "Task", "draw_tasks", "read_tasks_csv", "Traffic"]
