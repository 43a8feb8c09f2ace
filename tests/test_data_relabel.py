"""Goal relabelling: positives within d_max on one trajectory, negatives beyond it or elsewhere."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scaleframe.data import OfflineDataset, RelabelConfig, RelabelledPairs, RelabelledSampler


def dataset(lengths=(60, 45, 50), collide_last=True) -> OfflineDataset:
    n = sum(lengths)
    collisions = np.zeros(n, bool)
    if collide_last:
        collisions[np.cumsum(lengths) - 2] = True  # the last action of each trajectory collides
    return OfflineDataset.from_arrays(np.zeros((n, 4, 4, 3), np.uint8), list(lengths),
                                      np.zeros((n, 2), np.float32), collisions, np.zeros((n, 3)),
                                      ["morning", "afternoon", "morning"][: len(lengths)])


def test_positives_lie_within_d_max_ahead_on_the_same_trajectory():
    ds = dataset()
    b = RelabelledSampler(ds, RelabelConfig(d_max=29), seed=1).sample(4000)
    pos = ~b["negative"]
    t, g = b["t"][pos].numpy(), b["goal"][pos].numpy()
    assert (ds.traj_id[t] == ds.traj_id[g]).all()
    assert ((g - t) >= 0).all() and ((g - t) <= 29).all()
    assert (b["offset"][pos].numpy() == g - t).all()
    assert (b["t_next"] == b["t"] + 1).all() and (ds.traj_id[b["t_next"]] == ds.traj_id[b["t"]]).all()
    assert set(np.unique(g - t)) == set(range(30))  # every offset 0..d_max occurs


def test_negatives_on_other_trajectories_share_the_frames_condition_unless_it_has_no_other():
    # morning: trajectories 0, 2 and 3; afternoon: trajectory 1 alone
    ds = OfflineDataset.from_arrays(np.zeros((200, 4, 4, 3), np.uint8), [60, 45, 50, 45],
                                    np.zeros((200, 2), np.float32), np.zeros(200, bool), np.zeros((200, 3)),
                                    ["morning", "afternoon", "morning", "morning"])
    cfg = RelabelConfig(d_max=29, negative_fraction=0.9, other_trajectory_share=1.0)
    b = RelabelledSampler(ds, cfg, seed=3).sample(6000)
    neg = b["negative"].numpy()
    t, g = b["t"].numpy()[neg], b["goal"].numpy()[neg]
    light = np.array(["morning", "afternoon", "morning", "morning"])
    src, dst = ds.traj_id[t], ds.traj_id[g]
    assert (src != dst).all()
    morning = light[src] == "morning"
    assert (light[dst][morning] == "morning").all()  # never the afternoon trajectory
    assert set(np.unique(dst[src == 0])) == {2, 3}  # both other morning trajectories are drawn
    assert (light[dst][~morning] == "morning").all()  # the lone afternoon one falls back to any other
    # the retired switch loads at its old value only
    assert RelabelConfig(other_same_condition=True) == RelabelConfig()
    with pytest.raises(ValueError, match="relabel.other_same_condition is no longer a setting"):
        RelabelConfig(other_same_condition=False)


def test_negatives_are_beyond_d_max_or_on_another_trajectory():
    ds = dataset()
    b = RelabelledSampler(ds, RelabelConfig(d_max=29, negative_fraction=0.5), seed=2).sample(4000)
    neg = b["negative"].numpy()
    assert 0.4 < neg.mean() < 0.6
    t, g = b["t"].numpy()[neg], b["goal"].numpy()[neg]
    same = ds.traj_id[t] == ds.traj_id[g]
    assert (np.abs(g - t)[same] > 29).all()
    assert 0.2 < same.mean() < 0.8  # both kinds of negatives occur
    assert (b["offset"].numpy()[neg] == -1).all()


def test_rewards_and_terminals_follow_the_paper():
    ds = dataset()
    b = RelabelledSampler(ds, RelabelConfig(d_max=29), seed=3).sample(6000)
    neg, k = b["negative"].numpy(), b["offset"].numpy()
    collided = ds.collisions[b["t"].numpy()]
    r, done = b["reward"].numpy(), b["terminal"].numpy()
    reached = ~neg & (k == 0)
    assert (r[reached] == 0).all() and (done[reached] == 1).all()
    crash = ~neg & ~reached & collided
    assert crash.any() and (r[crash] == -10).all() and (done[crash] == 1).all()
    step = ~neg & ~reached & ~collided
    assert (r[step] == -1).all() and (done[step] == 0).all()
    assert (r[neg] == -1).all() and (done[neg] == 0).all()
    assert RelabelConfig(d_max=29).v_min == -30


def test_history_is_the_last_h_frames_clamped_at_the_trajectory_start():
    ds = dataset()
    b = RelabelledSampler(ds, RelabelConfig(history=4), seed=4).sample(2000)
    t, h = b["t"].numpy(), b["history"].numpy()
    start = ds.traj_start[ds.traj_id[t]]
    assert (h[:, -1] == t).all()
    assert (h == np.maximum(t[:, None] - np.array([3, 2, 1, 0]), start[:, None])).all()


def test_same_seed_same_batches_and_dataset_items_are_reproducible():
    ds = dataset()
    a = RelabelledSampler(ds, seed=7).sample(64)
    b = RelabelledSampler(ds, seed=7).sample(64)
    assert all(torch.equal(a[k], b[k]) for k in a)
    pairs, again = RelabelledPairs(ds, seed=5), RelabelledPairs(ds, seed=5)
    assert all(torch.equal(pairs[i][k], again[i][k]) for i in (0, 10, 99) for k in pairs[0])
    assert len(pairs) == 60 + 45 + 50 - 3  # every frame with a successor
    batch = torch.utils.data.default_collate([pairs[i] for i in range(8)])
    assert batch["history"].shape == (8, 4)
