"""A registry of foreign formats per kind of data (templates, 2D keypoints, masks, ...).

Each format registers a loader and a ``detect(path) -> bool`` used by ``--format auto``;
adding a format never touches the stages (pytorch3d's pluggable IO, in small).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from animrecon.errors import AnimreconError


@dataclass(frozen=True)
class Format:
    name: str
    description: str
    detect: Callable[[Path], bool]
    load: Callable


class FormatRegistry:
    def __init__(self, kind: str):
        self.kind = kind
        self.formats: dict[str, Format] = {}

    def register(self, name: str, description: str, detect: Callable[[Path], bool]):
        """Decorator registering ``load(path, **options)`` as format ``name``."""

        def wrap(load):
            self.formats[name] = Format(name, description, detect, load)
            return load

        return wrap

    def resolve(self, path: Path, fmt: str = "auto") -> Format:
        """The format named ``fmt``, or the first whose detector accepts ``path``."""
        path = Path(path)
        if not path.exists():
            raise AnimreconError(f"{path}: not found")
        if fmt != "auto":
            if fmt not in self.formats:
                raise AnimreconError(f"unknown {self.kind} format '{fmt}'; known: "
                                     f"{', '.join(self.formats) or 'none'}")
            return self.formats[fmt]
        for f in self.formats.values():
            if f.detect(path):
                return f
        raise AnimreconError(f"{path}: not a known {self.kind} format; pass --format, one of "
                             f"{', '.join(self.formats)}")

    def load(self, path: Path, fmt: str = "auto", **options):
        return self.resolve(path, fmt).load(Path(path), **options)


TEMPLATE_FORMATS = FormatRegistry("template")
