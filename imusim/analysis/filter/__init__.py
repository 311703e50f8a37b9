"""The reference GNSS/INS filter: a loosely coupled error-state EKF with feedback.

It shows, on imusim's own data, how the seed's error-state model (:mod:`imusim.nav.errorstate`)
becomes a working navigation filter, and it is the proof that a dataset's sensors, truth and
error parameters agree: over Monte Carlo runs its scores (:mod:`imusim.analysis.score.score`) are
consistent
(ANEES inside the chi-square bounds), on every shipped profile with GNSS and every IMU grade.

The modules, along the filter's seams:

* :mod:`~imusim.analysis.filter.params`: the dataset's error parameters as the filter takes them,
and
  how each error the generator injects is modelled (or bounded);
* :mod:`~imusim.analysis.filter.model`: the state layout in named blocks, F, G, Q of the augmented
  state and their exact discretization;
* :mod:`~imusim.analysis.filter.mechanize`: the total state and its prediction, the compensated IMU
  flown over an interval in one vectorized call;
* :mod:`~imusim.analysis.filter.measurements`: GNSS, odometer, barometer and magnetometer models and
  the Kalman update;
* :mod:`~imusim.analysis.filter.runner`: the loop, the feedback and the solution;
* :mod:`~imusim.analysis.filter.output`: the solution table and its writer;
* :mod:`~imusim.analysis.filter.montecarlo`: many runs of a profile, filtered and scored.

docs/score.md ("The reference filter") gives the equations and the measured consistency.
"""

from __future__ import annotations

from .model import StateLayout, state_layout
from .montecarlo import monte_carlo
from .output import write_solution
from .params import FilterError
from .runner import DEFAULT_INITIAL_SIGMA, FilterOptions, run_filter

__all__ = [
    "DEFAULT_INITIAL_SIGMA",
    "FilterError",
    "FilterOptions",
    "StateLayout",
    "monte_carlo",
    "run_filter",
    "state_layout",
    "write_solution",
]
