"""The errors every export raises: one paragraph naming what is wrong and what to do.

:class:`ExportError` (and its kinds) carries one paragraph; the command line prints it and exits
with status 2.  Every check runs before anything is created, so a refused export writes nothing,
and a failure while writing removes everything the export had made
(:class:`imusim.formats.staging.Staging`).
"""

from __future__ import annotations

__all__ = ["ExportDependencyError", "ExportError", "ExportExistsError"]


class ExportError(Exception):
    """An export that cannot be made; ``str(e)`` is one paragraph saying why and what to do.

    Nothing was written when it is raised (the checks run before anything is created, and a
    failure later removes everything the export had made).
    """


class ExportExistsError(ExportError):
    """The target exists and may not be replaced (no ``force``, or not an earlier export)."""


class ExportDependencyError(ExportError, ImportError):
    """An optional package the format needs is not installed (the message names the extra)."""
