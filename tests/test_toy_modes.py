from __future__ import annotations

import pytest

import bikc.builtins  # noqa: F401
from bikc.models.toy import mode_coverage

# Every generative head must cover both modes (loosely: >= 20% of samples near each). cvae is sampled
# from its prior here; at inference ACT sets z = 0, which picks one mode by design.
# Training steps per head (epsilon-prediction DDPM needs more than the others on this toy).
GENERATIVE = {
    "consistency": ({"name": "consistency"}, 1200),
    "ddpm": ({"name": "ddpm", "sampler": "ddim", "num_inference_steps": 10}, 3000),
    "cvae": ({"name": "cvae", "inference_latent": "prior", "kl_weight": 1.0, "d_model": 64, "dim_feedforward": 128,
              "n_encoder_layers": 1}, 1200),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(GENERATIVE))
def test_generative_heads_cover_both_modes(name):
    node, steps = GENERATIVE[name]
    cov = mode_coverage(node, steps=steps)
    assert cov["mode_a"] >= 0.2 and cov["mode_b"] >= 0.2, cov
    assert cov["near_a_mode"] >= 0.6, cov


def test_regression_head_averages_the_modes():
    cov = mode_coverage({"name": "regression"}, steps=600)
    assert cov["near_a_mode"] < 0.1, cov  # collapses to the mean, between the modes
