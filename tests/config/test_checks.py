"""wh_rl.config.checks: the range checks every schema runs, each one message naming the key."""

from __future__ import annotations

import pytest

from wh_rl.common.errors import UserError
from wh_rl.config.checks import ConfigError, one_of, require, require_choice, require_device, require_range


def test_each_check_names_the_key_and_the_value():
    require(True, "train.lr", 0.1, "unused")
    cases = [(lambda: require(False, "train.lr", -1.0, "must be positive"), "train.lr=-1.0: must be positive"),
             (lambda: require_choice("shift.rule", "best", ("nearest", "fcfs", "random")),
              "shift.rule='best': must be nearest, fcfs or random"),
             (lambda: require_device("device", "tpu"), "device='tpu': must be cpu, cuda, cuda:N or auto"),
             (lambda: require_range("layout.generator.height", [20, 10], 8, 256),
              "layout.generator.height=[20, 10]: must be [min, max] with 8 <= min <= max <= 256")]
    for check, message in cases:
        with pytest.raises(ConfigError) as raised:
            check()
        assert str(raised.value) == message and isinstance(raised.value, (UserError, ValueError))
    for device in ("cpu", "cuda", "cuda:1", "auto"):
        require_device("device", device)
    assert one_of(("a",)) == "a" and one_of(("a", "b")) == "a or b"
