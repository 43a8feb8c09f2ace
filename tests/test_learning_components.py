"""The learning components: each loss against a value worked out by hand, and output shapes."""

import math

import pytest
import torch
from scaleframe_plugins.affordance.cvae import (
    CVAEConfig,
    affordance_loss_eq4,
    cvae_gru,
    cvae_single,
    gaussian_kl_eq4,
)
from scaleframe_plugins.encoders.vqvae import VQVAEConfig, VQVAEEncoder, vqvae_loss
from scaleframe_plugins.novelty.ensemble import ensemble_disagreement
from scaleframe_plugins.novelty.fitting import RunningNorm
from scaleframe_plugins.novelty.rnd import rnd_novelty
from scaleframe_plugins.values.iql import (
    IQL,
    IQLConfig,
    awr_policy_loss_eq3,
    expectile_loss,
    negative_loss,
    q_loss_eq1,
    v_loss_eq2,
)

from scaleframe.interfaces import AffordanceModel, Encoder, NoveltyEstimator, Policy, ValueFunction
from scaleframe.plugins import load_plugins

ALL = torch.tensor([True, True])


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread, as training runs: on a shared CPU, more threads than cores are far slower."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def test_expectile_loss_weighs_residuals_above_v_by_tau():
    u = torch.tensor([2.0, -2.0, 0.0])
    # |0.7 - 0| * 4 = 2.8 ; |0.7 - 1| * 4 = 1.2 ; 0
    assert torch.allclose(expectile_loss(u, 0.7), torch.tensor([2.8, 1.2, 0.0]))


def test_q_loss_eq1_uses_the_bootstrapped_target_and_stops_at_terminals():
    q1, q2 = torch.tensor([-1.0, 0.5]), torch.tensor([-2.0, 0.0])
    reward, terminal, v_next = torch.tensor([-1.0, 0.0]), torch.tensor([0.0, 1.0]), torch.tensor([-2.0, -5.0])
    # targets: -1 + 0.5 * -2 = -2 ; 0 (terminal). squared errors: (1 + 0) and (0.25 + 0)
    loss = q_loss_eq1(q1, q2, reward, terminal, v_next, gamma=0.5, mask=ALL)
    assert loss.item() == pytest.approx((1.0 + 0.25) / 2)


def test_v_loss_eq2_is_the_masked_mean_of_the_expectile_loss():
    q_hat, v = torch.tensor([1.0, -1.0, 9.0]), torch.tensor([0.0, 0.0, 0.0])
    mask = torch.tensor([True, True, False])
    assert v_loss_eq2(q_hat, v, 0.9, mask).item() == pytest.approx((0.9 * 1 + 0.1 * 1) / 2)


def test_awr_policy_loss_eq3_weights_log_prob_by_clipped_exp_advantage():
    log_prob = torch.tensor([-1.0, -2.0])
    q_hat, v = torch.tensor([1.0, 10.0]), torch.tensor([0.0, 0.0])
    loss, weight = awr_policy_loss_eq3(log_prob, q_hat, v, beta=1.0, max_weight=5.0, mask=ALL)
    # weights e^1 and min(e^10, 5) = 5
    assert torch.allclose(weight, torch.tensor([math.e, 5.0]))
    assert loss.item() == pytest.approx((math.e * 1.0 + 5.0 * 2.0) / 2)


def test_negatives_are_regressed_to_v_min_with_smooth_l1():
    pred = torch.tensor([-30.0, -29.5, -20.0])
    # 0 ; 0.5 * 0.25 = 0.125 ; 10 - 0.5 = 9.5
    assert negative_loss(pred, -30.0, torch.tensor([True, True, True])).item() == pytest.approx(9.625 / 3)


def test_affordance_loss_eq4_is_weighted_prediction_plus_beta_kl():
    z_pred, z_target = torch.tensor([[0.0, 0.0]]), torch.tensor([[0.5, 2.0]])
    mu, log_var = torch.tensor([[1.0, 0.0]]), torch.tensor([[0.0, 0.0]])
    # SmoothL1 per dim: 0.5 * 0.25 = 0.125 and 2 - 0.5 = 1.5, mean 0.8125 ; KL = 0.5 * 1 = 0.5
    assert gaussian_kl_eq4(mu, log_var).item() == pytest.approx(0.5)
    loss, pred, kl = affordance_loss_eq4(z_pred, z_target, mu, log_var, 10.0, 2.0, torch.tensor([True]))
    assert (pred.item(), kl.item()) == pytest.approx((0.8125, 0.5))
    assert loss.item() == pytest.approx(10 * 0.8125 + 2 * 0.5)


def test_vqvae_loss_adds_reconstruction_codebook_and_weighted_commitment():
    x, x_hat = torch.zeros(1, 1, 1, 2), torch.tensor([[[[1.0, 1.0]]]])
    z_e, e = torch.tensor([[[[2.0]]]]), torch.tensor([[[[0.0]]]])
    total, parts = vqvae_loss(x, x_hat, z_e, e, commitment=0.25)
    # recon 1, codebook 4, commitment 0.25 * 4
    assert total.item() == pytest.approx(1 + 4 + 1)
    assert parts["recon"].item() == pytest.approx(1.0)


def test_rnd_novelty_is_the_squared_error_per_row():
    assert torch.allclose(rnd_novelty(torch.tensor([[1.0, 2.0]]), torch.tensor([[0.0, 0.0]])),
                          torch.tensor([5.0]))


def test_ensemble_disagreement_is_the_variance_across_members():
    preds = torch.tensor([[[0.0, 2.0]], [[2.0, 2.0]]])  # 2 members, 1 row, 2 outputs
    assert torch.allclose(ensemble_disagreement(preds), torch.tensor([0.5]))


def test_running_norm_matches_the_moments_of_all_batches_and_clips():
    norm = RunningNorm(1, clip=5.0)
    data = torch.tensor([[1.0], [2.0], [3.0], [4.0], [10.0]])
    norm.update(data[:2])
    norm.update(data[2:])
    assert norm.mean.item() == pytest.approx(4.0)
    assert norm.var.item() == pytest.approx(data.var(unbiased=False).item())
    assert norm(torch.tensor([[1000.0]])).item() == 5.0


def test_vqvae_maps_uint8_frames_to_layer_normed_latents():
    enc = VQVAEEncoder(VQVAEConfig(image_size=32, codebook_size=16, latent_dim=24))
    rgb = torch.randint(0, 256, (3, 32, 32, 3), dtype=torch.uint8)
    codes = enc.codes(rgb)
    assert codes.shape == (3, 64) and codes.dtype == torch.int64
    z = enc.encode(rgb)
    assert z.shape == (3, 24) and isinstance(enc, Encoder)
    assert torch.allclose(z.mean(-1), torch.zeros(3), atol=1e-5)  # LayerNorm at the end
    x_hat, z_e, e, _ = enc.reconstruct(enc.preprocess(rgb))
    assert x_hat.shape == (3, 3, 32, 32) and z_e.shape == e.shape == (3, 8, 8, 8)
    with pytest.raises(ValueError, match="32, 32, 3"):
        enc.encode(torch.zeros(1, 64, 64, 3, dtype=torch.uint8))


def test_augmentation_keeps_shape_range_and_only_jitters_the_input():
    enc = VQVAEEncoder(VQVAEConfig(image_size=32, max_shift=0))
    x = torch.rand(4, 3, 32, 32) * 2 - 1
    inp, target = enc.augment(x, torch.Generator().manual_seed(0))
    assert inp.shape == x.shape and inp.min() >= -1 and inp.max() <= 1
    assert torch.equal(target, x) and not torch.allclose(inp, x)


def test_iql_outputs_values_and_actions_within_limits():
    iql = IQL(IQLConfig(latent_dim=8, hidden=16))
    z, g = torch.randn(5, 8), torch.randn(5, 8)
    assert iql.value(z, g).shape == (5,)
    a = iql.act(z, g)
    assert a.shape == (5, 2) and (a.abs() <= torch.tensor([3.0, 2.52])).all()
    assert isinstance(iql, ValueFunction) and isinstance(iql, Policy)
    neg = torch.tensor([False, False, True, True, False])
    loss, metrics = iql.loss(z, g, torch.randn(5, 8), a, -torch.ones(5), torch.zeros(5), neg)
    assert loss.ndim == 0 and set(metrics) >= {"q", "v", "pi", "neg"}


def test_only_q_sends_gradient_into_the_latents():
    """Stage 2 fine-tunes the encoder by Q's gradient only (Eq. 1): V's expectile regression, V's
    negatives and the AWR policy train on detached latents. So the gradient that reaches z_t and
    z_g cannot depend on V's or the policy's weights: drawing those afresh must leave it exactly
    as it was. Every transition is terminal, so Q's target (r) does not read V either."""
    torch.manual_seed(0)
    iql = IQL(IQLConfig(latent_dim=8, hidden=16))
    z, g = torch.randn(6, 8), torch.randn(6, 8)
    neg = torch.tensor([False, False, False, True, True, False])  # positives and negatives: every term acts
    batch = (torch.randn(6, 8), torch.randn(6, 2), -torch.ones(6), torch.ones(6), neg)

    def latent_grads() -> tuple[torch.Tensor, torch.Tensor]:
        z_t, z_g = z.clone().requires_grad_(True), g.clone().requires_grad_(True)
        iql.zero_grad()
        loss, _ = iql.loss(z_t, z_g, *batch)
        loss.backward()
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in iql.v.parameters())  # V trains
        return z_t.grad.clone(), z_g.grad.clone()

    before = latent_grads()
    assert before[0].abs().sum() > 0 and before[1].abs().sum() > 0  # Q's gradient reaches both latents
    with torch.no_grad():
        for p in [*iql.v.parameters(), *iql.policy.parameters()]:
            p.copy_(torch.randn_like(p))
    after = latent_grads()
    assert torch.equal(before[0], after[0]) and torch.equal(before[1], after[1])


def test_relative_and_absolute_goal_embeddings_differ():
    z, g = torch.ones(1, 2), torch.full((1, 2), 3.0)
    rel = IQL(IQLConfig(latent_dim=2, goal_embedding="relative")).goal_input(z, g)
    ab = IQL(IQLConfig(latent_dim=2, goal_embedding="absolute")).goal_input(z, g)
    assert rel.tolist() == [[1.0, 1.0, 2.0, 2.0]] and ab.tolist() == [[1.0, 1.0, 3.0, 3.0]]


@pytest.mark.parametrize("factory", [cvae_gru, cvae_single])
def test_affordance_imagines_rolls_out_and_scores_codes(factory):
    model = factory(CVAEConfig(latent_dim=8, code_dim=4, hidden=16, gru_hidden=12, history=4))
    assert isinstance(model, AffordanceModel)
    history = torch.randn(3, 4, 8)
    assert model.imagine(history, torch.zeros(3, 4)).shape == (3, 8)
    codes = torch.randn(3, 5, 4)
    out = model.rollout(history, codes)
    assert out.shape == (3, 5, 8)
    # the second imagined step is the first step imagined from the slid history
    slid = torch.cat([history[:, 1:], out[:, :1]], dim=1)
    assert torch.allclose(out[:, 1], model.imagine(slid, codes[:, 1]), atol=1e-6)
    assert model.prior_log_prob(torch.zeros(2, 4)).tolist() == pytest.approx([-2 * math.log(2 * math.pi)] * 2)
    loss, metrics = model.loss(history, torch.randn(3, 8), torch.ones(3, dtype=torch.bool))
    assert loss.ndim == 0 and set(metrics) == {"aff_pred", "aff_kl"}


@pytest.mark.parametrize("name", ["rnd", "ensemble", "cvae"])
def test_novelty_estimators_score_far_latents_above_training_latents(name):
    pm = load_plugins()
    info = pm.get("novelty", name)
    model = info.build(info.component.config(latent_dim=4, steps=300, batch_size=64))
    assert isinstance(model, NoveltyEstimator)
    gen = torch.Generator().manual_seed(0)
    train = torch.randn(512, 4, generator=gen) * 0.3
    metrics = model.fit(train, generator=gen)
    assert "loss" in metrics
    seen, far = model.novelty(train[:64]), model.novelty(torch.full((64, 4), 3.0))
    assert seen.shape == (64,) and far.mean() > seen.mean()
    restored = info.build(info.component.config(latent_dim=4))
    restored.load_state_dict(model.state_dict())
    assert torch.allclose(restored.novelty(train[:8]), model.novelty(train[:8]))


def test_scale_method_names_its_components():
    pm = load_plugins()
    cfg = pm.get("method", "scale").component.config()
    assert cfg.components == {"encoder": "vqvae", "value": "iql", "affordance": "cvae-gru", "novelty": "rnd",
                              "planner": "mppi", "controller": "pose", "place": "contrastive"}
    for kind, name in cfg.components.items():
        assert name in pm.names(kind)
