"""The structured-config schemas (wh_rl.config.warehouse, wh_rl.config.learner, wh_rl.config.traces,
wh_rl.config.fleet): each range check raises one ConfigError that names the key, its value and the rule."""

from __future__ import annotations

import pytest

from wh_rl.config import ConfigError
from wh_rl.config import learner as learner_schema
from wh_rl.config.fleet import PolicyConfig, ShiftConfig
from wh_rl.config.traces import LiveConfig
from wh_rl.config.warehouse import EnvConfig, GeneratorConfig

CASES = [
    (GeneratorConfig, {"height": [5, 10]}, "layout.generator.height=[5, 10]: must be [min, max] with 7 <= min <= max "
                                           "<= 256"),
    (GeneratorConfig, {"orientation": "diagonal"}, "layout.generator.orientation='diagonal': must be horizontal, "
                                                   "vertical or random"),
    (GeneratorConfig, {"blocked_fraction": 0.5}, "layout.generator.blocked_fraction=0.5: must lie in [0, 0.3]"),
    (GeneratorConfig, {"count": 0}, "layout.generator.count=0: must be at least 1"),
    (EnvConfig, {"num_envs": 0}, "env.num_envs=0: must be at least 1"),
    (EnvConfig, {"layout_sampling": "rr"}, "env.layout_sampling='rr': must be fixed or random"),
    (EnvConfig, {"frame": [40]}, "env.frame=[40]: must be [height, width] with both at least 1"),
    (EnvConfig, {"curriculum_frames": 10}, "env.curriculum_frames=10: a curriculum draws maps at every reset "
                                           "(env.layout_sampling=random)"),
    (LiveConfig, {"port": 0}, "trace.port=0: must be a TCP port in [1, 65535]"),
    (learner_schema.OptimConfig, {"lr": 0}, "optim.lr=0: must be positive"),
    (learner_schema.OptimConfig, {"batch_size": 0}, "optim.batch_size=0: must be at least 1"),
    (learner_schema.LossConfig, {"gamma": 1.5}, "loss.gamma=1.5: must lie in [0, 1]"),
    (learner_schema.LossConfig, {"loss_function": "huberx"}, "loss.loss_function='huberx': must be l2, l1 or "
                                                             "smooth_l1"),
    (learner_schema.BufferConfig, {"size": 0}, "buffer.size=0: must be at least 1"),
    (learner_schema.ExplorationConfig, {"eps_start": 2}, "exploration.eps_start=2: must lie in [0, 1]"),
    (learner_schema.CollectorConfig, {"frames_per_batch": 0}, "collector.frames_per_batch=0: must be at least 1"),
    (learner_schema.TrainConfig, {"replications": 0}, "train.replications=0: must be at least 1"),
    (learner_schema.CheckpointConfig, {"interval_replications": 0}, "checkpoint.interval_replications=0: must be at "
                                                                    "least 1"),
    (learner_schema.LoggerConfig, {"backend": "x"}, "logger.backend='x': must be csv, tensorboard, wandb or none"),
    (learner_schema.ModelConfig, {"hidden": 0}, "model.hidden=0: must be at least 1"),
    (learner_schema.ModelConfig, {"channels": [32, 0, 64]}, "model.channels=[32, 0, 64]: every layer needs at least "
                                                            "one channel and a kernel of at least 1"),
    (learner_schema.EvalConfig, {"final_blocks": 0}, "eval.final_blocks=0: must be null (eval.blocks) or at least 1"),
    (ShiftConfig, {"vehicles": 0}, "shift.vehicles=0: must be at least 1"),
    (ShiftConfig, {"rule": "magic"}, "shift.rule='magic': must be dqn, nearest, rectilinear, fcfs, random, "
                                     "priority_nearest, hungarian, hungarian_urgency, rolling_horizon, policy, learned "
                                     "or hindsight"),
    (PolicyConfig, {"slack_scale_s": 0.0}, "shift.policy.slack_scale_s=0.0: must be seconds in (0, 86400]"),
]


@pytest.mark.parametrize("schema, values, message", CASES)
def test_a_bad_value_is_one_error_naming_the_key(schema, values, message):
    with pytest.raises(ConfigError) as raised:
        schema(**values)
    assert str(raised.value) == message


def test_the_defaults_pass_their_own_checks():
    for schema in (GeneratorConfig, EnvConfig, LiveConfig, ShiftConfig, PolicyConfig, learner_schema.ModelConfig,
                   learner_schema.OptimConfig, learner_schema.LossConfig, learner_schema.EvalConfig):
        schema()
