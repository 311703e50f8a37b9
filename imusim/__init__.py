"""imusim: inertial-navigation test data that navigation engineers can trust.

``imusim.simulate(profile)`` runs a profile in memory, ``imusim.generate(profile)`` writes it as a
dataset folder, ``imusim.load(folder)`` reads one back; ``docs/api.md`` documents them.  Heavy
modules are imported lazily so that ``import imusim`` stays cheap.
"""

__version__ = "0.1.0"

__all__ = ["__version__", "generate", "load", "simulate"]


def load(path, verify=True):
    """Load a dataset folder; see :func:`imusim.dataset.load`."""
    from .dataset import load as _load

    return _load(path, verify=verify)


def generate(
    profile,
    out=None,
    *,
    seed=0,
    rate_hz=None,
    imu=None,
    duration_s=None,
    force=False,
    compression=None,
    workers=None,
):
    """Write a dataset folder from a profile; see :func:`imusim.pipeline.generate`."""
    from .pipeline import generate as _generate

    return _generate(
        profile, out, seed=seed, rate_hz=rate_hz, imu=imu, duration_s=duration_s, force=force,
        compression=compression, workers=workers,
    )  # fmt: skip


def simulate(profile, *, seed=0, rate_hz=None, imu=None, duration_s=None, workers=None):
    """Run a profile in memory; see :func:`imusim.pipeline.simulate`."""
    from .pipeline import simulate as _simulate

    return _simulate(
        profile, seed=seed, rate_hz=rate_hz, imu=imu, duration_s=duration_s, workers=workers
    )
