"""Named shape checks (instead of bare asserts, which vanish under ``python -O``)."""

from __future__ import annotations

from animrecon.errors import ShapeError


def check_shape(name: str, x, spec: str) -> dict[str, int]:
    """Check ``x.shape`` against ``spec`` such as ``"... N 3"`` and return the named sizes.

    ``...`` (first only) admits any leading batch dims, a digit is a fixed size, a name binds
    a size. Raises ShapeError naming the argument, the expected and the actual shape.
    """
    dims = spec.split()
    shape = tuple(x.shape)
    batch = dims[0] == "..."
    tail = dims[1:] if batch else dims
    ok = len(shape) >= len(tail) if batch else len(shape) == len(tail)
    sizes: dict[str, int] = {}
    if ok:
        for dim, n in zip(tail, shape[len(shape) - len(tail):]):
            if dim.isdigit():
                ok = ok and n == int(dim)
            elif sizes.setdefault(dim, n) != n:
                ok = False
    if not ok:
        raise ShapeError(f"{name}: expected shape ({', '.join(dims)}), got {shape}")
    return sizes
