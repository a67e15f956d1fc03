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


def test_rows_without_a_gradient_stay_put_in_a_rows_group():
    """Per-frame rows fitted a mini-batch at a time: a row outside the step's batch keeps its
    value and moments (lazy Adam); plain Adam moves it on by its stale momentum. The row
    that is fitted at every step moves exactly as plain Adam moves it."""
    def run(rows: bool) -> torch.Tensor:
        x = torch.zeros(3, 2, requires_grad=True)
        step = [0]

        def closure():
            step[0] += 1
            batch = [0, 1] if step[0] <= 5 else [0]  # rows 0 and 1 for 5 steps, then row 0 alone
            return ((x[batch] - 1) ** 2).sum()

        adam([{"params": [x], "lr": 0.1, "rows": rows}], 10, closure, 1.0, 0.0, 100)
        return x.detach()

    lazy, plain = run(True), run(False)
    assert torch.equal(lazy[2], torch.zeros(2))  # never in a batch: never moved
    assert plain[1, 0] > lazy[1, 0] + 0.1  # plain Adam kept moving row 1 after its last visit
    torch.testing.assert_close(lazy[0], plain[0])
    # row 1 after its 5 visits: what plain Adam gives at 5 steps
    x = torch.zeros(2, requires_grad=True)
    adam([{"params": [x], "lr": 0.1}], 5, lambda: ((x - 1) ** 2).sum(), 1.0, 0.0, 100)
    torch.testing.assert_close(lazy[1], x.detach())
