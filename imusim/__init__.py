"""imusim: inertial-navigation test data that navigation engineers can trust.

``imusim.simulate(profile)`` runs a profile in memory, ``imusim.generate(profile)`` writes it as a
dataset folder, ``imusim.load(folder)`` reads one back; ``docs/api.md`` documents them.  They are
:func:`imusim.pipeline.simulate`, :func:`imusim.pipeline.generate` and
:func:`imusim.dataset.read.load` themselves, imported on first use so that ``import imusim`` stays
cheap.
"""

__version__ = "0.1.0"

__all__ = ["__version__", "generate", "load", "simulate"]

#: The public functions and the module each comes from, imported when first asked for.
_LAZY = {"generate": "pipeline", "simulate": "pipeline", "load": "dataset.read"}


def __getattr__(name):
    if name not in _LAZY:
        raise AttributeError(f"module 'imusim' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    globals()[name] = value  # asked for once
    return value


def __dir__():
    return sorted({*globals(), *_LAZY})
