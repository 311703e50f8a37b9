"""Forward mechanization: the seed's navigation-frame equations integrated forward.

Two integrators share one navigation core:

* :func:`integrate` is the reference.  It uses everything a dataset has: the rates sampled at
  both ends of each interval and their integrals (the increments).  From them it rebuilds each
  interval's rates, per axis, as a polynomial in time (``rebuild``, below), and integrates the
  body attitude, the specific force rotated by it and its second integral over that polynomial
  to rounding.
* :func:`strapdown` uses the increments alone, as a classic strapdown algorithm does: two-sample
  coning and sculling corrections with the exact constant-rate rotation terms.

Both take an IMU record (the CONVENTIONS imu columns: ``t`` [s], ``f_*`` [m/s^2], ``w_*``
[rad/s], ``dv_*`` [m/s], ``dtheta_*`` [rad]) and a truth row with the state at its first epoch,
and return a :class:`NavState`: latitude and longitude [rad], height [m], NED velocity [m/s] and
the attitude q_b^n at the record's epochs.

The modules of :mod:`imusim.nav.mechanization`, each importing only those listed before it:

* ``rhs``: the navigation-frame equations of motion (:func:`navigation_rhs`);
* ``state``: the solution (:class:`NavState`) and its errors against the truth
  (:func:`navigation_errors`);
* ``rebuild``: each interval's rates rebuilt from its samples and increments (quartics, two-piece
  models at kinks, quadratics at rate jumps);
* ``body``: the body rotation and specific-force integrals over the rebuilt rates (the reference
  front end);
* ``coning``: the same from the increments alone, two-sample coning and sculling (the strapdown
  front end);
* ``inertial``: the navigation core, the body integrals carried through the inertial frame with
  gravity;
* ``integrator``: a record, whole or in windows, through a front end and the core
  (:func:`integrate`, :func:`integrate_stream`, :func:`strapdown`).
"""

from __future__ import annotations

from .integrator import integrate, integrate_stream, strapdown
from .rhs import navigation_rhs
from .state import NavState, navigation_errors

__all__ = [
    "NavState",
    "integrate",
    "integrate_stream",
    "navigation_errors",
    "navigation_rhs",
    "strapdown",
]
