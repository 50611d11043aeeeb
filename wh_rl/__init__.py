"""wh_rl: deep-RL task selection for autonomous material-handling vehicles, on TorchRL."""

__version__ = "0.2.0"
