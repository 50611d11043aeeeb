"""A learning test at toy scale: the planner trained by the DQN on small generated maps for a couple of
minutes picks the nearest task on held-out maps it never saw better than the rectilinear rule."""

from __future__ import annotations

from wh_rl.config import EvaluateConfig, compose_config
from wh_rl.evaluate import evaluate_on, policy_config
from wh_rl.suite import heldout_layouts
from wh_rl.train import train

TOY = ["experiment=generalize", "train.progress=false", "layout.generator.count=60", "layout.generator.height=[10,16]",
       "layout.generator.width=[10,16]", "env.frame=[16,16]", "train.max_frames=15000", "eval.interval_replications=0",
       "checkpoint.interval_replications=100000", "buffer.warmup_frames=2000", "optim.updates_per_batch=4",
       "exploration.anneal_frames=10000", "loss.target_update_frames=2000", "seed=0"]


def test_a_short_run_on_small_maps_beats_the_rectilinear_rule_on_held_out_maps(tmp_path):
    """15,000 action steps (about two minutes on one thread here); numbers seen: docs/recipe.md."""
    train(compose_config(TOY), tmp_path)
    run = EvaluateConfig(checkpoint=str(tmp_path), task_count=4, replications=200, seed=0, device="cpu")
    checkpoint, cfg = policy_config(run)
    layouts = {layout.name: layout for layout in heldout_layouts()}
    for name in ("generated-1000003", "generated-1000007", "small"):  # 16x27, 28x21 (larger than training), 10x10
        reports = evaluate_on(checkpoint, cfg, run, layouts[name], 200)[1]
        planner, rule = reports["dqn"]["0"]["mean"], reports["rectilinear"]["0"]["mean"]
        assert planner >= rule + 3 or planner >= 99.0, (name, planner, rule)
        assert reports["dqn"]["no_selection"] <= 2.0, (name, reports["dqn"])
