"""YAML files users write (configs, angle keyframes, skeleton specs), read one way."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from animrecon.errors import AnimreconError


def read_yaml(path: Path, what: str, error: type[AnimreconError] = AnimreconError) -> Any:
    """The parsed file (an empty one is ``{}``); a missing file or bad YAML raises ``error``
    with one line naming the file, and the line of the problem."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a text file; expected the YAML of a {what}") from None
    try:
        return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)) or {}  # libyaml: 10x faster
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" line {mark.line + 1}" if mark else ""
        raise error(f"{path}:{line} not valid YAML ({getattr(exc, 'problem', exc)})") from None
