"""The example third-party plugin does what its README says."""

import torch
from plugin_fixtures import KNN_EXAMPLE, activate, deactivate


def test_knn_novelty_is_distance_to_nearest_training_latents():
    entries = activate(KNN_EXAMPLE)
    try:
        from scaleframe_knn_novelty import KnnNovelty, KnnNoveltyConfig

        est = KnnNovelty(KnnNoveltyConfig(k=1))
        train = torch.tensor([[0.0, 0.0], [10.0, 0.0]])
        est.fit(train)
        scores = est.novelty(torch.tensor([[0.0, 1.0], [10.0, 3.0], [5.0, 0.0]]))
        assert torch.allclose(scores, torch.tensor([1.0, 3.0, 5.0]))
        restored = KnnNovelty(KnnNoveltyConfig(k=1))
        restored.load_state_dict(est.state_dict())
        assert torch.equal(restored.novelty(train), torch.zeros(2))
    finally:
        deactivate(entries, ("scaleframe_knn_novelty",))
