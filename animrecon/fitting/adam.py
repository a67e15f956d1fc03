"""The Adam loop every fitter runs: per-group learning rates on a cosine decay, early stop."""

from __future__ import annotations

import math

import torch


def adam(groups: list[dict], iters: int, closure, floor: float, tol: float, patience: int,
         on_iter=None, settle: int = 0) -> list[float]:
    """Adam over parameter ``groups`` with each group's learning rate decayed along a cosine
    to ``floor`` times its own; stops early once the loss has not improved by ``tol``
    (relative) for ``patience`` iterations, counted from iteration ``settle`` on (before it
    the energy itself may still change: an annealed kernel). ``closure()`` returns the loss.
    Returns the loss of each iteration."""
    if iters <= 0:
        return []
    opt = torch.optim.Adam(groups)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda k: floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * k / iters)))
    history, best, since = [], math.inf, 0
    for k in range(iters):
        opt.zero_grad(set_to_none=True)
        loss = closure()
        loss.backward()
        opt.step()
        sched.step()
        value = float(loss.detach())
        history.append(value)
        if on_iter is not None:
            on_iter()
        if k < settle:
            continue
        if value < best * (1 - tol):
            best, since = value, 0
        else:
            since += 1
            if since >= patience:
                break
    return history
