"""The learner: the Q-networks (``models``, ``planner``), the double-DQN update (``loss``), what feeds it
(``data``: collector, replay buffer, hindsight), the run's progress, checkpoints, and a trained policy as a
greedy actor or model file (``policy``), and a planner's search as a walk on its move map (``walk``). The loop
itself is
``wh_rl.train``."""

from wh_rl.learner.checkpoint import CheckpointError, load_checkpoint, resolve_checkpoint, save_checkpoint
from wh_rl.learner.loss import TrainingDiverged, make_loss, make_optimizer
from wh_rl.learner.models import make_actor, make_exploration_policy, make_q_network
from wh_rl.learner.policy import (
    export_model,
    greedy_on_own_map,
    load_actor,
    on_other_maps,
    save_model,
    with_fixed_task_count,
)
from wh_rl.learner.walk import play_walks, walking_network

__all__ = ["CheckpointError", "load_checkpoint", "resolve_checkpoint", "save_checkpoint", "TrainingDiverged",
           "make_loss", "make_optimizer", "make_actor", "make_exploration_policy", "make_q_network", "export_model",
           "greedy_on_own_map", "load_actor", "on_other_maps", "save_model", "with_fixed_task_count", "play_walks",
           "walking_network"]
