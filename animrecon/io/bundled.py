"""Models shipped inside the package, loaded by name.

``pig``: the PIG model (MIT licence; ``animrecon/data/models/pig/``, its README names the
source). A name stands for the model's folder where a model is imported (``import-template
pig``, ``synth.pig_model``) and for its template artifact where a template is read
(``--template pig``, ``fit pig``): that artifact is imported once into the user's cache
(``$ANIMRECON_CACHE``, else ``$XDG_CACHE_HOME/animrecon``, else ``~/.cache/animrecon``) and
read from there, so stage keys see one unchanging file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from animrecon import __version__

MODELS = Path(__file__).resolve().parents[1] / "data" / "models"
NAMES = ("pig",)


def is_model_name(value: str | Path) -> bool:
    """A bare name of a shipped model (``pig``), not a path."""
    return str(value) in NAMES


def model_dir(value: str | Path) -> Path:
    """The shipped model's folder for a name; any other value as the path it is."""
    return MODELS / str(value) if is_model_name(value) else Path(value)


def cache_dir() -> Path:
    root = os.environ.get("ANIMRECON_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "animrecon")
    return Path(root)


def template_path(name: str) -> Path:
    """The template artifact of a shipped model, imported into the cache on first use (a
    temporary folder when the cache cannot be written)."""
    from animrecon.io.pig import load_pig
    from animrecon.io.template import write_template

    for folder in (cache_dir(), Path(tempfile.gettempdir()) / "animrecon"):
        path = folder / f"{name}-{__version__}.h5"
        if path.is_file() and path.with_suffix(".ply").is_file():  # (the PLY is written last)
            return path
        try:
            folder.mkdir(parents=True, exist_ok=True)
            write_template(path, load_pig(model_dir(name)), created="1970-01-01T00:00:00+00:00")
            return path
        except OSError:
            continue
    raise OSError(f"cannot write the {name} template into {cache_dir()} or the temporary folder")
