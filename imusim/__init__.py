"""imusim: inertial-navigation test data that navigation engineers can trust.

``imusim.simulate(profile)`` runs a profile in memory, ``imusim.generate(profile)`` writes it as a
dataset folder, ``imusim.load(folder)`` reads one back; ``docs/api.md`` documents them.  They are
:func:`imusim.pipeline.simulate`, :func:`imusim.pipeline.generate` and
:func:`imusim.dataset.read.load` themselves, imported on first use so that ``import imusim`` stays
cheap.
"""

from .core.lazy import lazy_exports as _lazy_exports

__version__ = "0.1.0"

__all__ = ["__version__", "generate", "load", "simulate"]

#: The public functions and the module each comes from, imported when first asked for.
_LAZY = {"generate": "pipeline", "simulate": "pipeline", "load": "dataset.read"}
__getattr__, __dir__ = _lazy_exports(__name__, _LAZY)
