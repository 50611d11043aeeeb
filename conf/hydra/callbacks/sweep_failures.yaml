# A sweep (-m) whose jobs failed on a user's mistake ends with one line naming them, exit 1
# (wh_rl.common.cli.SweepFailures); in the defaults of every wh_rl app.
sweep_failures:
  _target_: wh_rl.common.cli.SweepFailures
