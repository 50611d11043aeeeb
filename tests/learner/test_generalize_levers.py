"""The levers of training across layouts: 1-6 tasks a replication, a curriculum over map size
(wh_rl.learner.data.set_curriculum), and a supervised warm start (wh_rl.learner.warm_start); each key's bad
values get one clear error."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from wh_rl.config import ConfigError, compose_config
from wh_rl.learner.data import set_curriculum
from wh_rl.learner.loss import make_loss, make_optimizer
from wh_rl.learner.models import make_actor
from wh_rl.learner.warm_start import warm_start
from wh_rl.warehouse.factory import CURRICULUM_START, curriculum_share, env_layouts, make_env

SMALL_SET = ["experiment=generalize", "layout.generator.count=12", "layout.generator.height=[10,16]",
             "layout.generator.width=[10,16]", "env.frame=[16,16]", "env.num_envs=8", "collector.frames_per_batch=8",
             "loss.target_update_frames=800"]


def test_each_replication_draws_its_task_count_and_repeats_the_first_task_in_spare_slots():
    cfg = compose_config([*SMALL_SET, "task_count=4", "env.min_task_count=2"])
    env = make_env(cfg, num_envs=200, seed=0)
    td = env.reset()
    tasks = td["task_positions"]
    distinct = torch.tensor([len({tuple(p) for p in row.tolist()}) for row in tasks])
    assert set(distinct.tolist()) == {2, 3, 4}
    repeated = (tasks == tasks[:, :1]).all(-1)  # the slots equal to the first task
    assert torch.equal(repeated.sum(1), 1 + 4 - distinct)
    assert torch.equal(td["task_distances"][repeated], td["task_distances"][:, :1].expand(-1, 4)[repeated])
    task_code = cfg.env.codes.task
    assert torch.equal((td["observation"][:, -1] == task_code).flatten(1).sum(1), distinct)


def test_a_curriculum_opens_the_maps_smallest_first():
    cfg = compose_config([*SMALL_SET, "env.curriculum_frames=1000"])
    assert curriculum_share(cfg, 0) == CURRICULUM_START
    assert curriculum_share(cfg, 500) == pytest.approx(CURRICULUM_START + (1 - CURRICULUM_START) / 2)
    assert curriculum_share(cfg, 5000) == 1.0
    layouts, _ = env_layouts(cfg)
    sizes = [each.num_pathway_cells for each in layouts]
    assert sizes == sorted(sizes)
    env = make_env(cfg, num_envs=64, seed=0)
    set_curriculum(cfg, env, 0)
    assert env.base_env.sampled_layouts == 2  # ceil(0.1 * 12)
    assert int(env.reset()["layout_index"].max()) <= 1
    set_curriculum(cfg, env, 1000)
    assert env.base_env.sampled_layouts == 12
    assert curriculum_share(compose_config(SMALL_SET), 0) == 1.0


def test_the_warm_start_fits_exact_q_values_and_copies_them_to_the_target():
    cfg = compose_config([*SMALL_SET, "train.warm_start_updates=60", "loss.gamma=0.95", "optim.lr=0.003"])
    torch.manual_seed(0)
    env = make_env(cfg, seed=1)
    actor = make_actor(cfg, env)
    loss_module, target_updater = make_loss(cfg, actor)
    optimizer = make_optimizer(cfg, loss_module)
    first = warm_start(replace(cfg, train=replace(cfg.train, warm_start_updates=1)), make_env(cfg, seed=1), actor,
                       optimizer, target_updater)
    last = warm_start(cfg, make_env(cfg, seed=1), actor, optimizer, target_updater)
    assert last < first / 3
    online = loss_module.value_network_params.flatten_keys()
    target = loss_module.target_value_network_params.flatten_keys()
    assert all(torch.equal(online[key], target[key]) for key in online.keys())


@pytest.mark.parametrize("override, message", [
    (["env.min_task_count=7"], "env.min_task_count=7: must lie in [1, task_count=6]"),
    (["env.curriculum_frames=-1"], "env.curriculum_frames=-1: must be >= 0 (0: off)"),
    (["env.curriculum_frames=100", "env.layout_sampling=fixed"],
     "env.curriculum_frames=100: a curriculum draws maps at every reset (env.layout_sampling=random)"),
    (["train.warm_start_updates=-5"], "train.warm_start_updates=-5: must be >= 0"),
    (["model.iterations=0"], "model.iterations=0: must be at least 1"),
])
def test_bad_values_of_the_new_keys_name_the_key(override, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(").replace(")", r"\)")):
        compose_config(["experiment=generalize", *override])
