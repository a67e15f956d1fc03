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
    A group with ``"rows": True`` holds per-frame parameters (one row a frame) fitted a few
    frames at a step: a row whose gradient is zero at a step (its frame was not in the step's
    mini-batch) keeps its value and its Adam moments (a lazy Adam), where plain Adam would
    move it on by its stale momentum, about ten steps' worth after each visit.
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
        idle = _idle_rows(opt)
        opt.step()
        _restore(opt, idle)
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


def _idle_rows(opt: torch.optim.Optimizer) -> list[tuple]:
    """For each parameter of a ``rows`` group, the rows whose gradient is all zero, with their
    values and Adam moments before the step."""
    idle = []
    for g in opt.param_groups:
        if not g.get("rows"):
            continue
        for p in g["params"]:
            if p.grad is None or p.dim() == 0:
                continue
            rows = p.grad.reshape(len(p), -1).eq(0).all(1)
            if bool(rows.any()):
                st = opt.state.get(p, {})
                idle.append((p, rows, p.detach()[rows].clone(),
                             {k: v[rows].clone() for k, v in st.items() if torch.is_tensor(v) and v.shape == p.shape}))
    return idle


def _restore(opt: torch.optim.Optimizer, idle: list[tuple]) -> None:
    with torch.no_grad():
        for p, rows, value, moments in idle:
            p[rows] = value
            st = opt.state[p]
            for k, v in moments.items():
                st[k][rows] = v
