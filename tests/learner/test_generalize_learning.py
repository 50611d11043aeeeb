"""A learning test at toy scale: the planner trained by the DQN on small generated maps for a couple of
minutes picks the nearest task on held-out maps it never saw better than the rectilinear rule."""

from __future__ import annotations

from wh_rl.config import EvaluateConfig, compose_config
from wh_rl.learner.evaluation import evaluate_on, policy_config
from wh_rl.train import train
from wh_rl.warehouse.suite import heldout_layouts

TOY = ["experiment=generalize", "train.progress=false", "layout.generator.count=60", "layout.generator.height=[10,16]",
       "layout.generator.width=[10,16]", "env.frame=[16,16]", "train.max_frames=15000", "eval.interval_replications=0",
       "checkpoint.interval_replications=100000", "buffer.warmup_frames=2000", "optim.updates_per_batch=4",
       "exploration.anneal_frames=10000", "loss.target_update_frames=2000", "seed=0"]


def test_a_short_run_on_small_maps_beats_the_rectilinear_rule_on_a_held_out_map(tmp_path):
    """15,000 action steps, 1,300 updates (about two minutes alone on one thread here): on a held-out 16x27
    map, larger than any it trained on, where racks mislead the rectilinear rule (66% within 0 ft with 4
    tasks), the planner selected the closest task in 94% of 200 searches, 6% selecting none (seen
    December 20, 2026). The shipped recipe (docs/recipe.md) reaches 100% everywhere."""
    train(compose_config(TOY), tmp_path)
    run = EvaluateConfig(checkpoint=str(tmp_path), task_count=4, replications=200, seed=0, device="cpu")
    checkpoint, cfg = policy_config(run)
    layout = next(each for each in heldout_layouts() if each.name == "generated-1000003")
    reports = evaluate_on(checkpoint, cfg, run, layout, 200)[1]
    planner, rule = reports["dqn"]["0"]["mean"], reports["rectilinear"]["0"]["mean"]
    assert 60.0 < rule < 72.0
    assert planner >= rule + 10.0, (planner, rule)
    assert reports["dqn"]["no_selection"] <= 15.0, reports["dqn"]
