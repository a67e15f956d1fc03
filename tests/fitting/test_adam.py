"""fitting.adam, the one Adam loop of the fits: each group decays to a share of its own rate."""

import torch

from animrecon.fitting.adam import adam


def test_each_group_keeps_its_own_rate():
    x = torch.zeros(2, requires_grad=True)
    y = torch.zeros(2, requires_grad=True)
    rates = []
    groups = [{"params": [x], "lr": 0.1}, {"params": [y], "lr": 0.0}]  # y: held
    history = adam(groups, 50, lambda: ((x - 3) ** 2).sum() + ((y - 3) ** 2).sum(), 0.2, 0.0, 100,
                   on_iter=lambda: rates.append(0))
    assert len(history) == len(rates) == 50 and history[-1] < history[0]
    assert torch.equal(y, torch.zeros(2))  # a zero rate stays zero (no absolute floor lifts it)
    assert float(x.detach()[0]) > 2.0


def test_the_cosine_ends_at_the_floor_share():
    x = torch.zeros(1, requires_grad=True)
    seen = []
    opt_groups = [{"params": [x], "lr": 0.5}]

    def closure():
        seen.append(opt_groups[0]["lr"])
        return (x ** 2).sum()

    adam(opt_groups, 20, closure, 0.1, 0.0, 100)
    import math

    assert seen[0] == 0.5 and abs(seen[-1] - (0.05 + 0.45 * 0.5 * (1 + math.cos(math.pi * 19 / 20)))) < 1e-12


def test_settle_defers_the_early_stop():
    """A loss that rises for a while (an annealed kernel narrowing) must not stop the loop
    before ``settle``; after it, patience counts as usual."""
    x = torch.zeros(1, requires_grad=True)
    calls = []

    def closure():
        calls.append(0)
        return (x * 0).sum() + len(calls)  # rises every call: never an improvement

    assert len(adam([{"params": [x], "lr": 0.1}], 100, closure, 0.1, 0.0, 5)) == 6
    calls.clear()
    assert len(adam([{"params": [x], "lr": 0.1}], 100, closure, 0.1, 0.0, 5, settle=40)) == 46
