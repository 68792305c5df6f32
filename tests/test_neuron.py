"""The SFA neuron: integer forward, straight-through backward, exact unfolding into binary steps."""

import torch

from tracker.spiking import MultiSpike, SpikeConv, fold_steps, quantize_spikes, unfold_spikes


def test_forward_rounds_half_up_and_clips():
    x = torch.tensor([-3.0, 0.0, 0.49, 0.5, 1.5, 2.5, 3.4999, 3.5, 4.0, 9.0])
    counts = quantize_spikes(x, 4) * 4
    assert counts.tolist() == [0, 0, 0, 1, 2, 3, 3, 4, 4, 4]


def test_output_is_count_over_levels():
    out = MultiSpike(4)(torch.linspace(-2, 6, 101))
    assert torch.equal(out * 4, torch.round(out * 4))
    assert out.min() == 0 and out.max() == 1


def test_straight_through_gradient_inside_closed_range():
    x = torch.tensor([-0.5, 0.0, 0.3, 2.7, 4.0, 4.5], requires_grad=True)
    y = quantize_spikes(x, 4)
    assert torch.equal(y.detach() * 4, torch.tensor([0.0, 0.0, 0.0, 3.0, 4.0, 4.0]))
    y.sum().backward()
    # d(count/4)/dx = 1/4 inside [0, 4] (boundaries included), 0 outside.
    assert x.grad.tolist() == [0.0, 0.25, 0.25, 0.25, 0.25, 0.0]


def test_unfold_gives_binary_steps_that_sum_to_the_count():
    gen = torch.Generator().manual_seed(0)
    s = quantize_spikes(torch.randn(3, 5, 7, generator=gen) * 3, 4)
    steps = unfold_spikes(s, 4)
    assert steps.shape == (12, 5, 7)
    assert set(steps.unique().tolist()) <= {0.0, 1.0}
    assert torch.equal(steps.unflatten(0, (4, 3)).sum(0), s * 4)
    # Steps are ordered: b_t = 1[count >= t], so later steps never fire where earlier ones did not.
    by_step = steps.unflatten(0, (4, 3))
    assert bool((by_step[1:] <= by_step[:-1]).all())


def test_conv_on_binary_steps_equals_conv_on_counts():
    torch.manual_seed(0)
    layer = SpikeConv(6, 8, 3, padding=1, bias=True)
    x = torch.randn(2, 6, 9, 9) * 3
    integer = layer(x)
    layer.unfold = True
    spikes = layer(x)
    assert torch.allclose(integer, spikes, atol=1e-5)
    assert not torch.allclose(integer, torch.zeros_like(integer))


def test_fold_is_mean_over_steps():
    per_step = torch.arange(8.0)  # T=4 steps x B=2 samples, step-major
    assert fold_steps(per_step, 4).tolist() == [3.0, 4.0]
