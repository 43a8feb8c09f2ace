"""n-step Q targets built from the relabelled batch: reward sums, discounts, successors, terminals."""

import numpy as np
import pytest
import torch

from scaleframe.data import RelabelConfig
from scaleframe.training.stage2 import n_step_targets

GAMMA = 0.99


def batch(t: list[int], k: list[int], negative: list[bool]) -> dict[str, torch.Tensor]:
    t_, k_ = torch.tensor(t), torch.tensor(k)
    reached = (k_ == 0) & ~torch.tensor(negative)
    return {"t": t_, "offset": k_, "negative": torch.tensor(negative), "t_next": t_ + 1,
            "reward": torch.where(reached, 0.0, -1.0), "terminal": reached.float()}


def geometric(n: int) -> float:
    return (1.0 - GAMMA ** n) / (1.0 - GAMMA)


def test_positives_collect_up_to_n_rewards_then_bootstrap_or_end_at_the_goal():
    collisions = np.zeros(100, bool)
    out = n_step_targets(batch([20, 10, 0], [25, 3, 0], [False] * 3), collisions, 8, GAMMA, RelabelConfig())
    # k = 25 > n: 8 step rewards, bootstrap from t + 8 with gamma^8
    assert out["reward"][0].item() == pytest.approx(-geometric(8), rel=1e-5)
    assert out["t_next"][0].item() == 28 and out["terminal"][0].item() == 0.0
    assert out["discount"][0].item() == pytest.approx(GAMMA ** 8, rel=1e-5)
    # k = 3 <= n: the goal is reached after 3 steps, terminal with the goal reward 0
    assert out["reward"][1].item() == pytest.approx(-geometric(3), rel=1e-5)
    assert out["terminal"][1].item() == 1.0 and out["t_next"][1].item() == 13
    # k = 0 keeps its one-step target
    assert out["reward"][2].item() == 0.0 and out["terminal"][2].item() == 1.0


def test_a_collision_on_the_way_ends_the_return_with_the_collision_reward():
    collisions = np.zeros(100, bool)
    collisions[13] = True  # the action at frame 13 ends in a collision
    out = n_step_targets(batch([10], [10], [False]), collisions, 8, GAMMA, RelabelConfig())
    expected = -geometric(3) + GAMMA ** 3 * -10.0
    assert out["reward"][0].item() == pytest.approx(expected, rel=1e-5)
    assert out["terminal"][0].item() == 1.0 and out["t_next"][0].item() == 14


def test_negatives_keep_their_one_step_fields():
    out = n_step_targets(batch([30], [-1], [True]), np.zeros(100, bool), 8, GAMMA, RelabelConfig())
    assert out["t_next"][0].item() == 31 and out["reward"][0].item() == -1.0
    assert out["discount"][0].item() == pytest.approx(GAMMA)
