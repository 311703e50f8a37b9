"""Running the filter many times: Monte Carlo runs of a profile, filtered and scored."""

from __future__ import annotations

import contextlib
import os

from .runner import FilterOptions, run_filter

__all__ = ["monte_carlo"]


#: Environment of spawned workers (where fork is not available): one BLAS thread from the start,
#: for the same reason as :func:`one_blas_thread`.
_WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _worker_environment():
    saved = {k: os.environ.get(k) for k in _WORKER_ENV}
    os.environ.update(_WORKER_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _one_run(job):
    """Simulate run ``seed`` of a profile, filter it with each variant, score each solution."""
    from ...pipeline import simulate
    from ..score.score import score

    profile, seed, sim, variants = job
    ds = simulate(profile, seed=seed, **sim)
    out = {}
    for name, options in variants.items():
        out[name] = score(ds, run_filter(ds, options))  # seed None: the run's own
    return out


def monte_carlo(profile, runs, variants=None, *, first_seed=0, processes=None, **simulate_kw):
    """Filter and score ``runs`` simulated runs of a profile; the consistency over all of them.

    Each run is :func:`imusim.simulate` with seed ``first_seed + r`` (its own sensor errors),
    filtered by :func:`run_filter` with each of ``variants`` (the initial error drawn with the
    run's seed unless a variant sets one) and scored by :func:`imusim.analysis.score.score.score`;
    :func:`imusim.analysis.score.score.combine_runs` gives the ANEES over the runs.  Runs go to
    ``processes``
    worker processes (default: the machine's cores), forked (or, where there is no fork,
    spawned: then call this under ``if __name__ == "__main__":`` in a script).

    Parameters
    ----------
    profile : str, Path or dict
        A profile (a shipped name, a file, or a dict as read from YAML).
    runs : int
        Number of runs (at least 2).
    variants : mapping of str to FilterOptions, optional
        Filter settings to compare on the same data; default ``{"filter": FilterOptions()}``.
    **simulate_kw
        ``rate_hz``, ``imu``, ``duration_s`` for :func:`imusim.simulate`.

    Returns
    -------
    dict of str to imusim.analysis.score.score.BatchScore
        Per variant.
    """
    import multiprocessing as mp

    from ..score.score import combine_runs

    variants = dict(variants or {"filter": FilterOptions()})
    if isinstance(profile, (str, os.PathLike)) and os.path.exists(profile):
        profile = os.fspath(profile)
    jobs = [(profile, first_seed + r, simulate_kw, variants) for r in range(runs)]
    processes = max(1, min(processes or os.cpu_count() or 1, runs))
    if processes == 1:
        results = [_one_run(j) for j in jobs]
    else:
        # Forked workers share the parent's modules; where there is no fork they are spawned,
        # and then a script must call this under ``if __name__ == "__main__":``.
        method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        with _worker_environment():
            pool = mp.get_context(method).Pool(processes)
        try:
            results = pool.map(_one_run, jobs, chunksize=1)
            pool.close()
            pool.join()
        finally:
            pool.terminate()
            pool.join()
    seeds = [first_seed + r for r in range(runs)]
    return {name: combine_runs([r[name] for r in results], seeds) for name in variants}
