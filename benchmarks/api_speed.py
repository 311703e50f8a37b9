"""Benchmark: the in-memory API and the pytest plugin's cache, against floors measured here.

Prints one table (best of N, in this process after the imports, as a user's test session sees
it):

* ``simulate``: ``imusim.simulate("car", duration_s=60)``, a 60 s drive at 100 Hz with the
  profile's automotive IMU, GNSS, odometer and barometer (6001 epochs);
* ``cache hit``: the pytest plugin's ``imusim_dataset`` for the same inputs when the entry is in
  the cache (the profile resolved to compute the key, every file's sha256 checked, the tables
  read);
* floors: resolving the profile alone (part of every call: the cache key is the resolved
  profile), and reading the tables without any check.

Usage: ``python benchmarks/api_speed.py [--repeat N]``.  No timing is asserted in the tests.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()

    import imusim
    from imusim.dataset.read import load
    from imusim.pipeline import resolve
    from imusim.pytest_plugin import DatasetCache

    kw = {"duration_s": 60}
    imusim.simulate("car", **kw)  # warm: first-call costs (lazy imports, caches) are not ours
    with tempfile.TemporaryDirectory() as tmp:
        cache = DatasetCache(Path(tmp))
        cache.get("car", **kw)  # fills the entry
        entry = next(Path(tmp).iterdir())
        rows = [
            (
                "simulate('car', duration_s=60)",
                best(lambda: imusim.simulate("car", **kw), args.repeat),
            ),
            ("cache hit (imusim_dataset)", best(lambda: cache.get("car", **kw), args.repeat)),
            ("floor: resolve the profile", best(lambda: resolve("car"), args.repeat)),
            (
                "floor: read the tables, no check",
                best(lambda: load(entry, verify=False), args.repeat),
            ),
        ]
        assert cache.built == 1, "the cache was rebuilt: the benchmark measured the wrong path"
    print(f"{'stage':<36} {'ms':>8}")
    for name, seconds in rows:
        print(f"{name:<36} {seconds * 1e3:8.1f}")


if __name__ == "__main__":
    main()
