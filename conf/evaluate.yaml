# python -m wh_rl.evaluate checkpoint=<run dir or .pt> [task_count=N] [replications=10000] [seed=S]
#                          [layout=crossdock | layout=generated layout.generator.seed=S | suite=heldout]
#                          [precision=fp32]  (another precision than the model's own; marked in eval.json)
# Keys are typed by wh_rl.config.EvaluateConfig. task_count defaults to the checkpoint's, the map to
# the checkpoint's own; layout= picks another (a conf/layout option), suite=heldout the held-out maps.
defaults:
  - wh_rl_evaluate_schema
  - layout: null
  - _self_
  - override hydra/callbacks: sweep_failures

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d}/${now:%H-%M-%S}
