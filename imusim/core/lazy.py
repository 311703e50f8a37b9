"""Public names of a package imported from its submodules on first use (PEP 562).

A package ``__init__`` that re-exports its submodules' names eagerly would import them all
whenever any one submodule is imported (``imusim.profile.shipped`` would bring in pydantic and
every sensor).  :func:`lazy_exports` gives the package the module-level ``__getattr__`` and
``__dir__`` that import a name's submodule when the name is first asked for, so that
``from imusim.profile import load_profile`` works and costs nothing until it is used.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping

__all__ = ["lazy_exports"]


def lazy_exports(package: str, names: Mapping[str, str]) -> tuple[Callable, Callable]:
    """The ``(__getattr__, __dir__)`` of a package whose public names live in its submodules.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    names : mapping of str to str
        Each public name and the submodule it comes from, relative to the package
        (``{"load": "dataset.read"}``).

    Returns
    -------
    tuple of callable
        ``__getattr__`` imports the submodule of a name on its first use and keeps the value in
        the package (asked for once); ``__dir__`` lists the names with the package's own.
    """

    def __getattr__(name: str):
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{names[name]}", package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *names})

    return __getattr__, __dir__
