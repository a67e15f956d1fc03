"""MJCF models from files: an ``.xml`` (MuJoCo), or a model named in the ``myo-sim`` package;
compiled by mujoco into :class:`animrecon.models.mjcf.MJCFModel`."""

from __future__ import annotations

from pathlib import Path

from animrecon.errors import AnimreconError
from animrecon.models.mjcf import MJCFModel, from_mujoco


def load_mjcf(source: str | Path) -> MJCFModel:
    """An MJCF file (``.xml``), or a model named in ``myo-sim`` (``myoarm`` ...)."""
    try:
        import mujoco
    except ImportError:
        raise AnimreconError("MJCF models need the `mujoco` package: pip install mujoco") from None
    text = str(source)
    if not text.lower().endswith(".xml") and not Path(text).exists():
        try:
            import myo_sim
        except ImportError:
            raise AnimreconError(f"model '{text}' is neither an MJCF file nor loadable: named models come from the "
                                 "`myo-sim` package (pip install myo-sim)") from None
        import warnings

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                m = myo_sim.load_model(text)
        except ValueError as exc:
            raise AnimreconError(f"model '{text}': {exc}") from None
        return from_mujoco(m, text)
    path = Path(text)
    if not path.exists():
        raise AnimreconError(f"{path}: file not found (an MJCF model)")
    try:
        m = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "invalid"
        raise AnimreconError(f"{path}: cannot parse as MJCF: {first}") from None
    return from_mujoco(m, str(path))
