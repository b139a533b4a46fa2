"""Contract tests over every registered head, network and encoder (plugins included), and math tests."""

from __future__ import annotations

import math

import pytest
import torch

import bikc.builtins  # noqa: F401
from bikc.errors import ConfigError
from bikc.models.common import build_head
from bikc.models.encoders.base import ObsSpec
from bikc.models.heads.consistency import ConsistencyConfig, ConsistencyHead, curriculum_steps, karras_sigmas
from bikc.models.heads.cvae import kl_to_standard_normal
from bikc.models.heads.ddpm import DDPMConfig, DDPMHead, squared_cosine_betas
from bikc.plugins import load_plugins
from bikc.registry import ENCODERS, HEADS, NETWORKS

load_plugins(["plugins"], entry_points=True)  # plugins take the same contract tests
SHAPE = (4, 3)
COND = 6
SMALL_NET = {"name": "mlp", "hidden_dims": [32, 32]}


def make_head(name: str, seed: int = 0):
    torch.manual_seed(seed)
    return build_head({"name": name}, SMALL_NET, SHAPE, COND, 0, total_steps=100)


@pytest.mark.parametrize("name", HEADS.names())
def test_head_contract(name):
    head = make_head(name)
    x0 = torch.rand(5, *SHAPE) * 2 - 1
    cond = torch.randn(5, COND)
    loss, logs = head.loss(x0, cond, step=10)
    assert loss.ndim == 0 and torch.isfinite(loss) and isinstance(logs, dict)
    loss.backward()
    _check_gradients(head)
    assert isinstance(head.nfe, int) and head.nfe >= 1
    head.eval()
    a = head.sample(cond, generator=torch.Generator().manual_seed(3))
    b = head.sample(cond, generator=torch.Generator().manual_seed(3))
    assert a.shape == (5, *SHAPE) and torch.isfinite(a).all()
    torch.testing.assert_close(a, b)  # seed determinism
    twin = make_head(name, seed=1)
    twin.load_state_dict(head.state_dict())
    twin.eval()
    torch.testing.assert_close(twin.sample(cond, generator=torch.Generator().manual_seed(3)), a)  # state_dict round trip


@pytest.mark.parametrize("name", NETWORKS.names())
@pytest.mark.parametrize("T", [1, 16])
def test_network_contract(name, T):
    small = {"mlp": {"hidden_dims": [16]}, "unet1d": {"down_dims": [16, 32, 64]},
             "act_transformer": {"d_model": 32, "nhead": 4, "dim_feedforward": 64, "n_encoder_layers": 1, "n_decoder_layers": 1}}
    net = NETWORKS.build({"name": name, **small.get(name, {})}, sample_shape=(T, 14), cond_dim=20, keypose_dim=14)
    x = torch.randn(2, T, 14, requires_grad=True)
    out = net(x, torch.rand(2) * 10, torch.randn(2, 20))
    assert out.shape == (2, T, 14) and torch.isfinite(out).all()
    out.sum().backward()
    _check_gradients(net, x)


def _check_gradients(module: torch.nn.Module, *inputs: torch.Tensor) -> None:
    """After a backward pass: every trainable parameter got a finite gradient, most of them non-zero,
    and each input that requires grad got one (the output depends on it)."""
    params = [(n, p) for n, p in module.named_parameters() if p.requires_grad]
    missing = [n for n, p in params if p.grad is None]
    assert not missing, f"parameters without a gradient: {missing[:5]}"
    assert all(torch.isfinite(p.grad).all() for _, p in params)
    nonzero = sum(bool(p.grad.abs().sum() > 0) for _, p in params)
    assert nonzero >= 0.5 * len(params), f"only {nonzero} of {len(params)} parameters got a non-zero gradient"
    for x in inputs:
        assert x.grad is not None and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0


@pytest.mark.parametrize("variant", [{"conditioning": "film"}, {"conditioning": "concat"}, {"conditioning": "concat", "input_gain": True},
                                     {"conditioning": "film", "input_gain": True}, {"conditioning": "concat", "input_gate": True},
                                     {"conditioning": "concat", "input_gate": True, "input_gain": True},
                                     {"conditioning": "concat", "keypose_skip": True}])
def test_mlp_variants_condition_on_the_step_and_the_condition(variant):
    torch.manual_seed(0)
    net = NETWORKS.build({"name": "mlp", "hidden_dims": [16, 16], **variant}, sample_shape=(4, 14), cond_dim=20, keypose_dim=14)
    for p in net.parameters():  # zero-initialised FiLM and gain layers would hide the inputs' effect
        torch.nn.init.normal_(p, std=0.3)
    x, t, c = torch.randn(2, 4, 14), torch.rand(2) * 10, torch.randn(2, 20)
    out = net(x, t, c)
    assert out.shape == (2, 4, 14) and torch.isfinite(out).all()
    assert not torch.allclose(net(x, t + 3.0, c), out) and not torch.allclose(net(x, t, c + 1.0), out)
    assert not torch.allclose(net(x + 1.0, t, c), out)
    if variant.get("keypose_skip"):  # the last keypose_dim condition entries reach the output through a linear path
        c2 = c.clone()
        c2[:, -14:] += 1.0
        body = net(x, t, c2) - out
        net.kp_skip.weight.data.zero_()
        net.kp_skip.bias.data.zero_()
        assert not torch.allclose(body, net(x, t, c2) - net(x, t, c))


def test_mlp_smooth_basis_low_passes_the_network_output_but_not_the_gain_path():
    from bikc.models.networks.mlp import cosine_projection

    proj = cosine_projection(16, 4)
    assert torch.allclose(proj @ proj, proj, atol=1e-5) and torch.allclose(proj, proj.T)
    assert torch.allclose(proj @ torch.ones(16), torch.ones(16), atol=1e-5)  # a held keypose passes unchanged
    assert torch.allclose(cosine_projection(16, 16), torch.eye(16), atol=1e-5)
    torch.manual_seed(0)
    net = NETWORKS.build({"name": "mlp", "hidden_dims": [16, 16], "input_gain": True, "smooth_basis": 4}, sample_shape=(16, 14),
                         cond_dim=20)
    for p in net.parameters():
        torch.nn.init.normal_(p, std=0.3)
    x, t, c = torch.randn(2, 16, 14), torch.rand(2) * 10, torch.randn(2, 20)
    gain = net.gain(net.step_embed(t)).view(2, 1, 1)
    body = net(x, t, c) - gain * x  # the network's own part lies in the span of 4 cosines per dimension
    assert body.abs().mean() > 0.01
    assert torch.allclose(torch.einsum("ts,bsd->btd", proj, body), body, atol=1e-4)
    rough = net(x, t, c) - torch.einsum("ts,bsd->btd", proj, net(x, t, c))
    assert rough.abs().mean() > 0.01  # ...while x_t still reaches the output at full resolution
    with pytest.raises(ConfigError, match="smooth_basis"):
        NETWORKS.build({"name": "mlp", "smooth_basis": -1}, sample_shape=(16, 14), cond_dim=20)


@pytest.mark.parametrize("name", ENCODERS.names())
def test_encoder_contract(name):
    spec = ObsSpec(state_dim=14, obs_horizon=2, cameras=["top", "left_wrist"], image_shape=(40, 48))
    node = {"name": name, **({"width": 8, "feature_dim": 16} if name == "resnet18" else {})}
    enc = ENCODERS.build(node, spec=spec)
    obs = {"state": torch.randn(3, 2, 14), "images": {c: torch.randint(0, 255, (3, 2, 3, 40, 48), dtype=torch.uint8) for c in spec.cameras}}
    feat = enc(obs)
    assert feat.shape == (3, enc.out_dim) and torch.isfinite(feat).all()
    feat.sum().backward()
    _check_gradients(enc)
    enc.eval()
    torch.testing.assert_close(enc(obs), enc(obs))  # evaluation (centre crop) is deterministic
    twin = ENCODERS.build(node, spec=spec)
    twin.load_state_dict(enc.state_dict())
    twin.eval()
    torch.testing.assert_close(twin(obs), enc(obs))


def test_resnet_has_groupnorm_and_no_batchnorm():
    enc = ENCODERS.build({"name": "resnet18", "width": 8}, spec=ObsSpec(state_dim=14, cameras=["top"], image_shape=(32, 32)))
    kinds = {type(m).__name__ for m in enc.modules()}
    assert "GroupNorm" in kinds and not any("BatchNorm" in k for k in kinds)


def test_consistency_boundary_condition_and_scalings():
    head = ConsistencyHead(ConsistencyConfig(), net=torch.nn.Identity(), sample_shape=(1, 2), cond_dim=1, total_steps=100)
    c_skip, c_out, _ = head.scalings(torch.tensor([0.002, 80.0], dtype=torch.float64))
    assert c_skip[0].item() == pytest.approx(1.0) and c_out[0].item() == pytest.approx(0.0, abs=1e-12)
    assert c_skip[1].item() == pytest.approx(0.25 / ((80 - 0.002) ** 2 + 0.25))
    assert c_out[1].item() == pytest.approx(0.5 * (80 - 0.002) / math.sqrt(0.25 + 6400))


def test_consistency_sample_average_takes_the_mean_of_independent_draws():
    head = make_head("consistency").eval()
    cond = torch.randn(3, COND).repeat(64, 1)  # 64 rows of each of 3 conditions
    single = head.sample(cond, generator=torch.Generator().manual_seed(1))
    assert head.cfg.sample_average == 1 and head.nfe == 1
    head.configure_sampling(sample_average=16)
    mean = head.sample(cond, generator=torch.Generator().manual_seed(1))
    assert mean.shape == single.shape and head.nfe == 1  # one batched call
    spread = lambda x: x.view(64, 3, *SHAPE).std(dim=0).mean().item()  # noqa: E731  - across rows of one condition
    assert spread(mean) < 0.4 * spread(single)  # ~1/4 for 16 independent draws
    centre = lambda x: x.view(64, 3, *SHAPE).mean(dim=0)  # noqa: E731
    assert (centre(mean) - centre(single)).abs().max().item() < 5 * spread(single) / 8  # the same distribution's mean
    head.configure_sampling(sample_average=1)
    torch.testing.assert_close(head.sample(cond, generator=torch.Generator().manual_seed(1)), single)  # unchanged draws
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="sample_average must be a whole number"):
            head.configure_sampling(sample_average=bad)


def test_karras_sigmas_and_curriculum():
    s = karras_sigmas(11, 0.002, 80.0, 7.0)
    assert s[0].item() == pytest.approx(0.002) and s[-1].item() == pytest.approx(80.0) and (s[1:] > s[:-1]).all()
    K = 1000  # K' = floor(1000 / (log2(16) + 1)) = 200
    assert curriculum_steps(0, K, 10, 160) == 11
    assert curriculum_steps(199, K, 10, 160) == 11 and curriculum_steps(200, K, 10, 160) == 21
    assert curriculum_steps(500, K, 10, 160) == 41  # mid-run: floor(500/200) = 2 doublings
    assert curriculum_steps(999, K, 10, 160) == 161 and curriculum_steps(5000, K, 10, 160) == 161


def test_consistency_warns_of_sample_sigmas_training_never_visits(caplog):
    fixed = lambda **kw: ConsistencyHead(ConsistencyConfig(s0=10, s1=10, **kw), net=torch.nn.Identity(),  # noqa: E731
                                         sample_shape=(1, 2), cond_dim=1, total_steps=30000)
    head = fixed()
    torch.testing.assert_close(head.trained_sigmas(), karras_sigmas(11, 0.002, 80.0, 7.0))  # one grid of 11
    with caplog.at_level("WARNING", logger="bikc"):
        head.configure_sampling(sample_sigmas=[0.9654, 12.3816])  # grid levels, as printed to 4 decimals
        assert head.untrained_sample_sigmas() == [] and not caplog.records
        head.configure_sampling(sample_sigmas=[0.821, 0.3183])
        assert [s for s, _ in head.untrained_sample_sigmas()] == [0.821]
        assert head.untrained_sample_sigmas()[0][1] == pytest.approx(0.965417, rel=1e-5)
        assert len(caplog.records) == 1 and "0.821" in caplog.text and "0.965417" in caplog.text
        caplog.clear()
        fixed(sample_sigmas=[2.0])  # a config that names one warns when the head is built
        assert len(caplog.records) == 1 and "2.51522" in caplog.text
    # the paper's curriculum visits the union of its grids: 11, 21, ..., 161 levels (nested), all of 161's
    curriculum = ConsistencyHead(ConsistencyConfig(), net=torch.nn.Identity(), sample_shape=(1, 2), cond_dim=1, total_steps=1000)
    torch.testing.assert_close(curriculum.trained_sigmas(), karras_sigmas(161, 0.002, 80.0, 7.0))
    level = float(karras_sigmas(161, 0.002, 80.0, 7.0)[100])
    curriculum.configure_sampling(sample_sigmas=[level])
    assert curriculum.untrained_sample_sigmas() == []
    curriculum.configure_sampling(sample_sigmas=[level * 1.01])
    assert len(curriculum.untrained_sample_sigmas()) == 1


def test_consistency_loss_weighting_and_pseudo_huber():
    """With a network that outputs zeros, f(x, sigma) = c_skip x, so the loss has a closed form."""

    class Zero(torch.nn.Module):
        def forward(self, x, t, cond):
            return torch.zeros_like(x)

    head = ConsistencyHead(ConsistencyConfig(s0=2, s1=2), net=Zero(), sample_shape=(1, 2), cond_dim=1, total_steps=10)
    torch.manual_seed(0)
    x0 = torch.full((1, 1, 2), 0.3)
    loss, _ = head.loss(x0, torch.zeros(1, 1), step=0)  # N = 3 scales
    torch.manual_seed(0)
    sig = karras_sigmas(3, 0.002, 80.0, 7.0).float()
    n = torch.randint(0, 2, (1,)).item()
    z = torch.randn_like(x0)
    skip = lambda s: 0.25 / ((s - 0.002) ** 2 + 0.25)  # noqa: E731
    d = (skip(sig[n + 1]) * (x0 + sig[n + 1] * z) - skip(sig[n]) * (x0 + sig[n] * z)).flatten()
    c = 0.0064
    expected = (torch.sqrt((d**2).sum() + c**2) - c) / (sig[n + 1] - sig[n])
    assert loss.item() == pytest.approx(expected.item(), rel=1e-4)


def test_ddpm_schedule_and_noising_identity():
    betas = squared_cosine_betas(100)
    assert betas.max() <= 0.999 and (betas > 0).all()
    head = DDPMHead(DDPMConfig(), net=torch.nn.Identity(), sample_shape=(1, 2), cond_dim=1, total_steps=100)
    x0, eps = torch.randn(3, 1, 2), torch.randn(3, 1, 2)
    t = torch.tensor([0, 50, 99])
    abar = torch.cumprod(1 - betas, 0).float()[t].view(-1, 1, 1)
    torch.testing.assert_close(head.q_sample(x0, t, eps), abar.sqrt() * x0 + (1 - abar).sqrt() * eps)
    assert DDPMHead(DDPMConfig(sampler="ddpm"), net=torch.nn.Identity(), sample_shape=(1, 2), cond_dim=1, total_steps=100).nfe == 100
    assert head.nfe == 10
    head.configure_sampling(num_inference_steps=5)  # nfe follows the config (tools/eval.py --sampling)
    assert head.nfe == 5 and head.cfg.num_inference_steps == 5
    with pytest.raises(ValueError, match="num_inference_steps"):
        head.configure_sampling(num_inference_steps=500)
    with pytest.raises(KeyError, match="no setting 'steps'"):
        head.configure_sampling(steps=2)


class _StepRecorder(torch.nn.Module):
    """An epsilon network that predicts zero noise and records the timesteps it is called at."""

    def __init__(self):
        super().__init__()
        self.steps: list[int] = []

    def forward(self, x, t, cond):
        self.steps.append(int(t[0]))
        return torch.zeros_like(x)


def test_ddim_timestep_spacing_leading_and_trailing():
    for spacing, expected in (("leading", [90, 80, 70, 60, 50, 40, 30, 20, 10, 0]),
                              ("trailing", [99, 89, 79, 69, 59, 49, 39, 29, 19, 9])):
        net = _StepRecorder()
        head = DDPMHead(DDPMConfig(timestep_spacing=spacing), net=net, sample_shape=(1, 2), cond_dim=1, total_steps=100)
        out = head.sample(torch.zeros(4, 1))
        assert net.steps == expected and out.shape == (4, 1, 2) and torch.isfinite(out).all()
    # trailing starts where x is (nearly) pure noise: sqrt(abar_99) = 0.0005 against leading's sqrt(abar_90) = 0.14
    assert DDPMConfig(timestep_spacing="trailing", num_inference_steps=3).ddim_steps() == [99, 66, 32]
    with pytest.raises(ValueError, match="timestep_spacing"):
        DDPMConfig(timestep_spacing="middle")
    head = DDPMHead(DDPMConfig(), net=_StepRecorder(), sample_shape=(1, 2), cond_dim=1, total_steps=100)
    head.configure_sampling(timestep_spacing="trailing")  # tools/eval.py --sampling timestep_spacing=trailing
    assert head.cfg.ddim_steps()[0] == 99


def test_a_head_without_its_contract_cannot_be_built():
    from bikc.models.heads.base import Head

    class NoNfe(Head):
        def loss(self, x0, cond, step=None):
            return x0.sum(), {}

        def sample(self, cond, generator=None):
            return cond

    with pytest.raises(TypeError, match="nfe"):
        NoNfe(DDPMConfig(), torch.nn.Identity(), (1, 2), cond_dim=1, total_steps=1)


def test_cvae_kl_is_zero_at_the_prior():
    assert kl_to_standard_normal(torch.zeros(4, 32), torch.zeros(4, 32)).abs().max().item() == 0.0
    assert (kl_to_standard_normal(torch.ones(4, 32), torch.zeros(4, 32)) > 0).all()


def test_heads_networks_encoders_do_not_import_lightning():
    import subprocess
    import sys

    code = ("import sys, bikc.models.heads, bikc.models.networks, bikc.models.encoders;"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('lightning', 'pytorch_lightning')];"
            "assert not bad, bad; print('clean')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and "clean" in out.stdout, out.stderr
