"""Raw quaternion arithmetic against scipy's Rotation (an independent implementation)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from imusim.nav import quaternion as quat

angles = st.floats(-np.pi, np.pi)


@settings(max_examples=100, deadline=None)
@given(yaw=angles, pitch=st.floats(-np.pi / 2, np.pi / 2), roll=angles)
def test_euler_round_trip_and_scipy(yaw, pitch, roll):
    q = quat.from_euler(np.array([yaw]), np.array([pitch]), np.array([roll]))
    ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat(scalar_first=True)
    assert min(np.abs(q[0] - ref).max(), np.abs(q[0] + ref).max()) < 1e-15
    back = quat.from_euler(*quat.to_euler(q))
    # near the lock yaw and roll are ill-conditioned (1 / cos(pitch)), the rotation is not
    assert quat.angle_between(q, back)[0] < 1e-14


@settings(max_examples=200, deadline=None)
@given(yaw=angles, roll=angles, off=st.floats(0.0, 0.3), sign=st.sampled_from([-1.0, 1.0]))
def test_euler_round_trip_near_the_lock(yaw, roll, off, sign):
    """Within 0.3 rad of pitch +-90 deg (cos(pitch) from 0 to 0.3, the branch and its edge),
    to 1e-14 however close to the lock: with yaw and roll from atan2 of elements of order
    cos(pitch), the error would grow as eps / cos(pitch) (2e-13 at 89.97 deg)."""
    pitch = sign * (np.pi / 2 - off)
    q = quat.from_euler(np.array([yaw]), np.array([pitch]), np.array([roll]))
    back = quat.from_euler(*quat.to_euler(q))
    assert quat.angle_between(q, back)[0] < 1e-14


def test_gimbal_lock_keeps_the_rotation():
    for pitch in (np.pi / 2, -np.pi / 2):
        q = quat.from_euler(np.array([0.7]), np.array([pitch]), np.array([-0.4]))
        yaw, p, roll = quat.to_euler(q)
        assert roll[0] == 0.0 and abs(p[0] - pitch) < 1e-15
        assert quat.angle_between(q, quat.from_euler(yaw, p, roll))[0] < 1e-15


def test_rotate_dcm_and_back():
    rng = np.random.default_rng(0)
    R = Rotation.random(50, random_state=rng)
    q = R.as_quat(scalar_first=True)
    v = rng.normal(size=(50, 3))
    np.testing.assert_allclose(quat.rotate(q, v), R.apply(v), atol=1e-14)
    np.testing.assert_allclose(quat.to_dcm(q), R.as_matrix(), atol=1e-15)
    back = quat.from_dcm(R.as_matrix())
    assert np.max(quat.angle_between(q, back)) < 1e-14


def test_rotvec_and_cumulative_product():
    rng = np.random.default_rng(1)
    phi = rng.normal(scale=0.3, size=(1000, 3))
    phi[:10] *= 1e-9  # the small-angle branch
    q = quat.from_rotvec(phi)
    ref = Rotation.from_rotvec(phi).as_quat(scalar_first=True)
    np.testing.assert_allclose(q, ref, atol=1e-16, rtol=1e-15)
    np.testing.assert_allclose(quat.to_rotvec(q), phi, atol=1e-16, rtol=1e-14)
    seq = [q[0]]
    for k in range(1, len(q)):
        seq.append(quat.multiply(seq[-1], q[k]))
    scan = quat.cumulative_product(q)
    assert np.max(quat.angle_between(np.array(seq), scan)) < 1e-13


def test_wrap_pi():
    a = quat.wrap_pi(np.array([-np.pi, np.pi, 3 * np.pi, -3 * np.pi + 1e-9, 0.5]))
    assert a[0] == np.pi and a[1] == np.pi and a[2] == np.pi
    assert np.all((a > -np.pi) & (a <= np.pi))
