"""Independent, named random streams from one seed.

Every random term of a run (each sensor, each error term) draws from its own generator, keyed by
names, not by the order in which terms are created: adding a term, a sensor or a GNSS receiver
never changes the draws of the others.  The key is the run's seed plus a stable hash of each
name, fed to numpy's SeedSequence as its spawn key.
"""

from __future__ import annotations

import hashlib

import numpy as np


def _key(name: str) -> int:
    return int.from_bytes(hashlib.sha256(name.encode("utf-8")).digest()[:8], "little")


def stream(seed: int, *names: str) -> np.random.Generator:
    """A PCG64 generator for the random term named ``names`` of the run with ``seed``.

    >>> a = stream(7, "imu", "gyro", "arw").standard_normal(3)
    >>> b = stream(7, "imu", "gyro", "arw").standard_normal(3)
    >>> bool((a == b).all())
    True
    """
    ss = np.random.SeedSequence(entropy=int(seed), spawn_key=tuple(_key(n) for n in names))
    return np.random.Generator(np.random.PCG64(ss))
