"""The shipped profiles: the YAML files of the repository's ``trajectories/``, found by name.

``trajectories/`` is their one source.  A wheel carries the same files as the package data
``imusim/trajectories/`` (pyproject.toml maps the folder in at build time); a checkout or an
editable install reads them from ``trajectories/`` beside the package.  ``imusim generate
--profile car`` (or ``car.yaml``) uses ``car.yaml`` from there when no file of that name exists;
:func:`names` lists them and :func:`path` finds one.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["FOLDER", "find", "names", "path"]


def _folder() -> Path:
    package = Path(__file__).resolve().parents[1]
    installed = package / "trajectories"  # in a wheel
    return installed if installed.is_dir() else package.parent / "trajectories"


#: Where the shipped profiles are: in a wheel, the package's copy; in a checkout, the source.
FOLDER = _folder()


def names() -> list[str]:
    """The names of the shipped profiles (file names without ``.yaml``), sorted."""
    return sorted(p.stem for p in FOLDER.glob("*.yaml"))


def path(name: str) -> Path | None:
    """The shipped profile called ``name`` (with or without ``.yaml``), or None."""
    stem = str(name).removesuffix(".yaml")
    if not stem or "/" in stem or "\\" in stem or stem.startswith("."):
        return None
    candidate = FOLDER / f"{stem}.yaml"
    return candidate if candidate.is_file() else None


def find(text: str) -> Path | None:
    """A profile argument as the user gave it: an existing file wins, then a shipped name."""
    given = Path(text)
    if text and given.is_file():
        return given
    return path(text)
