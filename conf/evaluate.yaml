# python -m wh_rl.evaluate checkpoint=<run dir or .pt> [task_count=N] [replications=10000] [seed=S]
# Keys are typed by wh_rl.config.EvaluateConfig. task_count defaults to the checkpoint's.
defaults:
  - wh_rl_evaluate_schema
  - _self_

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d}/${now:%H-%M-%S}
