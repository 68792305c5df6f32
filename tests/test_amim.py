"""AMIM: the adaptive weight's arithmetic by hand, and the JSD estimator on a toy problem."""

import dataclasses
import math

import pytest
import torch

from training.amim import AdaptiveMIWeight, GlobalStatisticsNetwork, jsd_mi_estimate
from training.config import LossConfig

CFG = LossConfig(mi="adaptive", lambda_base=0.1, beta=0.05, eta=10.0, lambda_max=0.2, ema_momentum=0.9,
                 mi_warmup_steps=0)


def test_adaptive_weight_hand_computed():
    adw = AdaptiveMIWeight(CFG)
    # step 1: EMA starts at 0.5 -> Delta = 0 -> lambda = 0.1; EMA stays 0.5
    assert adw(0.5) == pytest.approx(0.1)
    # step 2: harder batch 0.6: Delta = tanh(10 * (0.5 - 0.6)) = tanh(-1) -> lambda = 0.1 + 0.05 tanh(1)
    assert adw(0.6) == pytest.approx(0.1 + 0.05 * math.tanh(1.0))
    assert adw.ema == pytest.approx(0.9 * 0.5 + 0.1 * 0.6)
    # step 3: easier batch 0.3 against EMA 0.51: Delta = tanh(2.1) -> lambda = 0.1 - 0.05 tanh(2.1)
    assert adw(0.3) == pytest.approx(0.1 - 0.05 * math.tanh(2.1))


def test_adaptive_weight_clamps_to_zero_and_lambda_max():
    adw = AdaptiveMIWeight(dataclasses.replace(CFG, beta=1.0, lambda_max=0.15))
    adw(0.5)
    assert adw(2.0) == pytest.approx(0.15)  # 0.1 + tanh(15) > lambda_max
    adw2 = AdaptiveMIWeight(dataclasses.replace(CFG, beta=1.0))
    adw2(0.5)
    assert adw2(0.0) == 0.0  # 0.1 - tanh(5) < 0


def test_ablation_modes_and_warmup():
    assert AdaptiveMIWeight(dataclasses.replace(CFG, mi="none"))(0.7) == 0.0
    fixed = AdaptiveMIWeight(dataclasses.replace(CFG, mi="fixed"))
    assert [fixed(v) for v in (0.5, 0.9, 0.1)] == [0.1, 0.1, 0.1]
    warm = AdaptiveMIWeight(dataclasses.replace(CFG, mi_warmup_steps=2))
    assert [warm(0.5), warm(0.9)] == [0.1, 0.1] and warm(0.9) != 0.1
    state = warm.state_dict()
    again = AdaptiveMIWeight(CFG)
    again.load_state_dict(state)
    assert again.ema == warm.ema and again.steps == 3


def _train_estimator(dependent: bool, steps: int = 300) -> float:
    torch.manual_seed(0)
    net = GlobalStatisticsNetwork(image_size=8, feat_channels=4, feat_tokens=4, hidden=64, kind="flat")
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    proj = torch.randn(3 * 8 * 8, 16) / 8
    estimates = []
    for _ in range(steps):
        image = torch.randn(32, 3, 8, 8)
        feats = (image.flatten(1) @ proj).view(32, 4, 4) if dependent else torch.randn(32, 4, 4)
        mi = jsd_mi_estimate(net, image, feats)
        opt.zero_grad()
        (-mi).backward()
        opt.step()
        estimates.append(float(mi.detach()))
    return sum(estimates[-50:]) / 50


def test_jsd_estimate_is_clearly_higher_for_dependent_pairs():
    dependent, independent = _train_estimator(True), _train_estimator(False)
    # For independent pairs the best statistic is T = 0, which gives -2 log 2 = -1.386.
    assert independent == pytest.approx(-2 * math.log(2), abs=0.1)
    assert dependent > independent + 0.5


def test_conv_statistics_network_shapes_and_batch_of_one():
    net = GlobalStatisticsNetwork(image_size=64, feat_channels=8, feat_tokens=16)
    assert net(torch.randn(3, 3, 64, 64), torch.randn(3, 8, 16)).shape == (3,)
    with pytest.raises(ValueError, match="at least 2"):
        jsd_mi_estimate(net, torch.randn(1, 3, 64, 64), torch.randn(1, 8, 16))
