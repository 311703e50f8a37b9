"""The directions of the filter's state that no reading sees, and how a feedback carries them.

A turn of the body together with both IMU triads leaves every reading as it was (the triads
read (I + E) times the body's rate and specific force, and (I + E + [theta x])(I - [theta x])
= I + E to first order); only a lever arm, the odometer's forward axis or a magnetometer, which
see the body itself, tell them apart, and weakly.  The filter must keep its prior's information
along that direction: :func:`carried` does so through each feedback.
"""

from __future__ import annotations

import numpy as np

from ...nav import errorstate as es
from ...nav import quaternion as quat
from .model import ATT

__all__ = ["carried", "null_directions"]


def null_directions(lay, C):
    """The directions of the state that no reading sees, one per body axis k whose turn both
    triads' misalignment states can follow: (eps = C e_k, E_a and E_g residuals -[e_k x]),
    as the columns of V (n, m), m <= 3 (C: T_b^n of the estimate)."""
    cols = []
    triads = [(lay.get(name), {e: c for c, e in enumerate(elems)})
              for name, elems in (("Ea", lay.Ea), ("Eg", lay.Eg))]  # fmt: skip
    for k in range(3):
        S = -es.skew(np.eye(3)[k])
        need = list(zip(*np.nonzero(S), strict=True))
        if not all(block is not None and set(need) <= have.keys() for block, have in triads):
            continue
        v = np.zeros(lay.n)
        v[ATT] = C[:, k]
        for block, have in triads:
            for e in need:
                v[block.start + have[e]] = S[e]
        cols.append(v)
    return np.stack(cols, axis=1) if cols else np.zeros((lay.n, 0))


def carried(P, x, lay, q):
    """P after the feedback of x at the estimate q (the one before it): the directions no
    reading sees carried to the new estimate's, every other direction as it was.

    A turn theta of the body together with both triads (E_a and E_g changed by -[theta x])
    leaves every reading as it was.  With the attitude error eps taken in the navigation frame
    about the estimate T_hat, it is the direction v = (eps = T_hat theta, E residuals
    -[theta x]) of the state (:func:`null_directions`), which F and H at T_hat leave without
    information.  Fed back, T_hat turns by R(-x_att), and v with it.  Kept in the old axes, P
    holds the observed directions' information along the new v, and the filter learns the
    tilt it cannot see: over the whole car drive with the ASM330LHH's misalignments it was
    overconfident in roll and pitch.  Turning all of P's attitude instead (R(-x_att) on its
    attitude rows, or the textbook reset I - [x_att x] / 2) moves the observed directions too,
    which the consumer IMU's 0.1 rad corrections on the aircraft show (its velocity ANEES 3.5
    became 3.8-5.1).  So G = I + (V' - V) V^+ maps the columns of V onto the turned V' and is
    the identity on the directions Euclidean-orthogonal to them."""
    if not np.any(x[ATT]):
        return P
    V = null_directions(lay, quat.to_dcm(q))
    if not V.shape[1]:
        return P
    R = quat.to_dcm(quat.from_rotvec(-x[ATT]))
    D = np.zeros_like(V)
    D[ATT] = (R - np.eye(3)) @ V[ATT]
    G = np.eye(lay.n) + D @ np.linalg.solve(V.T @ V, V.T)
    return G @ P @ G.T
