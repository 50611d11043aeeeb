"""wh_rl.warehouse.suite: the long-rack suite's sites (racks the length of the hall, the way round far longer than
a path through them) and evaluation's max_steps for searches that long."""

from __future__ import annotations

import pytest
import torch

from wh_rl.config import ConfigError, EvaluateConfig
from wh_rl.learner.evaluation import policy_config
from wh_rl.warehouse.oracle import distances_on
from wh_rl.warehouse.suite import LONG_RACKS, LONG_SITES, suite_layouts


def test_the_long_rack_sites_make_the_way_round_long():
    serpentine, longrack, *generated = suite_layouts("long")
    assert [each.name for each in (serpentine, longrack)] == list(LONG_RACKS)
    assert (serpentine.height, serpentine.width, longrack.height, longrack.width) == (40, 130, 12, 130)
    # across one rack row: 2 cells through it, the whole hall round it
    assert distances_on(serpentine.pathway, torch.tensor([[1, 64]]), torch.tensor([[[3, 64]]]))[0, 0] == 126
    assert distances_on(longrack.pathway, torch.tensor([[5, 64]]), torch.tensor([[[8, 64]]]))[0, 0] == 127
    assert [(each.name, each.height, each.width) for each in generated] == [
        (f"{kind}-{side}x{side}", side, side) for kind, side in LONG_SITES]
    # from the first aisle (row 1) to the second (row 5) across the first rack row (rows 3-4), mid-hall:
    # round the rack's nearer end (it spans columns 4-59: column 60 is 28 away), or round a serpentine's open end (3)
    long64, serpentine64 = generated[0], generated[3]
    assert distances_on(long64.pathway, torch.tensor([[1, 32]]), torch.tensor([[[5, 32]]]))[0, 0] == 4 + 2 * 28
    assert distances_on(serpentine64.pathway, torch.tensor([[1, 32]]), torch.tensor([[[5, 32]]]))[0, 0] == 4 + 2 * 29


def test_evaluation_runs_longer_searches_where_asked():
    assert policy_config(EvaluateConfig(checkpoint="models/general.pt", max_steps=1000))[1].env.max_steps == 1000
    assert policy_config(EvaluateConfig(checkpoint="models/general.pt"))[1].env.max_steps == 250
    with pytest.raises(ConfigError, match=r"^max_steps=0: must be at least 1 \(or left out: the checkpoint's "):
        EvaluateConfig(checkpoint="models/general.pt", max_steps=0)
