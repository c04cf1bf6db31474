"""Where the shipped MJCF models and object assets live, for editable and plain installs."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from fmgrasp_env.errors import ModelNotFoundError

__all__ = ["model_path", "models_dir"]


def models_dir() -> Path:
    """The ``models/`` folder: the repository's in an editable install, package data otherwise.

    ``pyproject.toml`` maps the top-level ``models/`` folder to the package ``fmgrasp_env.models``,
    so both install kinds resolve through :mod:`importlib.resources`.
    """
    root = Path(str(resources.files("fmgrasp_env.models")))
    if not root.is_dir():
        raise ModelNotFoundError(f"models folder not found at {root}; reinstall fmgrasp")
    return root


def model_path(*parts: str) -> Path:
    """Path of a file or folder below ``models/`` (e.g. ``model_path("iiwa14", "scene.xml")``).

    Raises:
        ModelNotFoundError: if it does not exist; the message lists what the folder holds.
    """
    path = models_dir().joinpath(*parts)
    if not path.exists():
        parent = path.parent
        have = sorted(p.name for p in parent.iterdir()) if parent.is_dir() else []
        raise ModelNotFoundError(
            f"model file {'/'.join(parts)} not found in {parent}; available: {', '.join(have) or 'none'}"
        )
    return path
