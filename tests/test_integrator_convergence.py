"""The reference integrator on smooth motion that imusim did not make, and at kinks.

The analytic drive (``analytic_drive.py``) is closed-form kinematics whose ideal IMU is derived
from the navigation-frame equations independently of imusim's generator and inverse; it is
written through the public writer and flown by ``imusim verify``.  The tests here run a quarter
of an hour at 100 Hz; the full hour and the convergence table are in
``benchmarks/integrator_convergence.py``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from analytic_drive import AnalyticDrive
from click.testing import CliRunner
from scipy.integrate import quad

from imusim.cli import main
from imusim.dataset import read_table
from imusim.nav import mechanization as mech
from imusim.nav.inverse import ideal_imu
from imusim.nav.mechanization import body, integrator, rebuild

KEYS = ("horizontal_m", "vertical_m", "velocity_mps", "attitude_rad")


def _errors(c, quadratic=False, monkeypatch=None):
    """Worst errors of the reference integrator on columns c (the truth's ideal IMU)."""
    if quadratic:
        monkeypatch.setattr(rebuild, "_QUADRATIC_ONLY", True)
    try:
        nav = mech.integrate(c, {k: v[0] for k, v in c.items()})
    finally:
        if quadratic:
            monkeypatch.setattr(rebuild, "_QUADRATIC_ONLY", False)
    return {k: float(v.max()) for k, v in mech.navigation_errors(nav, c).items()}


@pytest.fixture(scope="module")
def quarter_hour(tmp_path_factory):
    """The analytic drive, 900 s at 100 Hz, written as a dataset (extended-precision truth)."""
    return AnalyticDrive(900.0).write(tmp_path_factory.mktemp("analytic") / "drive", 100.0)


def test_analytic_drive_obeys_the_navigation_equations():
    """The drive's f and w, fed to the seed's right-hand side, give its own derivatives: the two
    derivations (the drive's, and imusim's navigation_rhs) agree."""
    d = AnalyticDrive(600.0, precise=False)
    rng = np.random.default_rng(7)
    t = rng.uniform(1.0, 599.0, 300)
    H = 1e-4
    t = t[np.min(np.abs(t[:, None] - d.breakpoints[None, :]), axis=1) > 3 * H]
    s, sp, sm = d.state(t), d.state(t + H), d.state(t - H)
    pos_rate, v_dot, q_dot = mech.navigation_rhs(
        s["lat"], s["alt"], s["v_ned"], s["q"], s["f_b"], s["w_b"]
    )

    def fd(key):
        return (sp[key] - sm[key]) / (2 * H)

    # Central differences: error ~H^2 / 6 times the third derivative (1e-8 of a 100 m/s^4 jerk
    # rate), and rounding of a few ulp over 2H.
    assert np.max(np.abs(pos_rate[:, 0] - fd("lat"))) < 1e-11  # rad/s
    assert np.max(np.abs(pos_rate[:, 1] - fd("lon"))) < 1e-11
    assert np.max(np.abs(pos_rate[:, 2] - fd("alt"))) < 1e-6  # m/s
    assert np.max(np.abs(v_dot - fd("v_ned"))) < 1e-6  # m/s^2
    assert np.max(np.abs(q_dot - fd("q"))) < 1e-7


@pytest.mark.parametrize("rate", [10.0, 100.0])
def test_analytic_increments_are_exact(rate):
    """The increments: Gauss-Legendre per smooth piece (8 nodes at 100 Hz, 16 at 10 Hz) equals
    32 nodes to 1e-17 of the increment's scale (|rate| T), i.e. it has converged, and agrees
    with scipy's adaptive quad to quad's own accuracy (1e-13), on random intervals and on
    intervals that a breakpoint splits."""
    d = AnalyticDrive(600.0)
    rng = np.random.default_rng(11)
    T = 1.0 / rate
    a = np.concatenate([rng.uniform(1.0, 590.0, 12), d.breakpoints[:6] - 0.37 * T])
    b = a + T
    ext = np.hstack(d.increments(a, b))  # in the working precision
    fine = np.hstack(d.increments(a, b, nodes=32))
    got = np.asarray(ext, float)
    f_a, w_a = (np.linalg.norm(np.asarray(x, float), axis=1) for x in d.rates(a))
    scale = np.repeat(np.stack([f_a, w_a], -1), 3, axis=1) * T  # |f| T for dv, |w| T for dtheta
    # Converged to the working precision (extended: 1e-19), well below float64 rounding.
    tol = max(1e-17, 8 * float(np.finfo(d.work).eps))
    assert np.all(np.abs(np.asarray(ext - fine, float)) <= tol * scale)
    for i in range(a.size):
        pts = [p for p in d.breakpoints if a[i] < p < b[i]] or None
        for j in range(6):

            def rate_of(x, j=j):
                f, w = d.rates(np.array([x]))
                return float((f if j < 3 else w)[0, j % 3])

            ref = quad(rate_of, a[i], b[i], points=pts, epsabs=0.0, epsrel=1e-13, limit=200)[0]
            assert abs(got[i, j] - ref) <= 1e-13 * scale[i, j], (a[i], j, got[i, j], ref)


def test_analytic_drive_through_verify(quarter_hour):
    """The issue's acceptance run, a quarter of the hour: foreign smooth motion, flown by
    ``imusim verify`` itself.

    The hour's bounds (1e-7 m, 1e-7 m, 2e-10 m/s, 2e-13 rad; met in the benchmark with 1.3e-8,
    2.2e-8, 3.7e-11, 4.0e-15) scaled by a quarter: the horizontal, velocity and attitude errors
    grow about linearly with time in this regime and the vertical one faster (it e-folds in
    570 s), so the scaling is conservative.  Measured: 4.0e-9 m, 2.5e-9 m, 5.0e-12 m/s,
    2.3e-15 rad.
    """
    r = CliRunner().invoke(main, ["verify", str(quarter_hour), "--json"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output)
    assert rep["epochs"] == 90_001 and rep["duration_s"] == 900.0
    for key, bound in zip(KEYS, (2.5e-8, 2.5e-8, 5e-11, 5e-14), strict=True):
        assert rep[key] < bound, (key, rep[key])


def test_the_quadratic_rebuild_is_not_enough_there(quarter_hour, monkeypatch):
    """The same data through the quadratic rebuild alone (the integrator before this one): a
    hundred times worse in every error but the vertical, so the test above is not blind."""
    c = read_table(quarter_hour, "truth")
    new = _errors(c)
    old = _errors(c, quadratic=True, monkeypatch=monkeypatch)
    for key in ("horizontal_m", "velocity_mps", "attitude_rad"):
        assert old[key] > 100 * new[key], (key, old[key], new[key])
    assert old["vertical_m"] > 3 * new["vertical_m"]


def test_convergence_is_of_high_order():
    """25 -> 50 Hz on the analytic drive (10 minutes, smooth pulses): the quartic rebuild gains
    more than 2^4.5 = 22 in position and attitude (measured 660 and 160; the quadratic one
    gains 16).  From 20 Hz it gains 20 and 63: at 20 Hz the horizontal error is 2.2e-6 m, 24
    times below what the looser kink-run test of the previous version gave (5.2e-5 m)."""
    d = AnalyticDrive(600.0, precise=False)
    coarse, fine = (_errors(d.window(d.epochs(r))) for r in (25.0, 50.0))
    assert fine["horizontal_m"] < coarse["horizontal_m"] / 22
    assert fine["attitude_rad"] < coarse["attitude_rad"] / 22


def _no_loss_case(name, rate):
    if name in ("car", "aircraft"):
        from conftest import shipped_trajectory

        traj = shipped_trajectory(name)
        return ideal_imu(traj, traj.epoch_times(rate))
    d = AnalyticDrive(600.0, roll_power={"kinked": 4, "jumps": 1}[name], precise=False)
    return d.window(d.epochs(rate))


#: Rounding allowance of the no-loss test [m, m, m/s, rad]: where both rebuilds are at the
#: float64 floor their errors are rounding, not truncation.  One-ulp changes of the IMU columns
#: move one integrator's errors by up to 0 m, 9e-10 m, 1.1e-12 m/s and 4e-16 rad (drive_1h at
#: 200 Hz, flown in one window as here; the cases here are shorter than its hour).  The
#: benchmark's allowance for verify's hour, cut into row groups, is larger.
ROUNDING = dict(zip(KEYS, (1e-9, 1e-9, 1e-12, 5e-16), strict=True))


@pytest.mark.parametrize(
    "name, rate",
    [
        ("car", 10.0),
        ("car", 20.0),
        ("car", 200.0),
        ("aircraft", 10.0),
        ("aircraft", 20.0),
        ("kinked", 20.0),
        ("kinked", 50.0),
        ("jumps", 100.0),
    ],
)
def test_no_loss_where_the_rates_are_not_smooth(name, rate, monkeypatch):
    """At kinks, at low rates and at the float64 floor the adaptive rebuild is not worse than
    the quadratic one.

    imusim's ramps (C^1 and C^2 rates, kinks at segment starts and inside segments, many on
    epochs), the analytic drive with C^2 roll rates ("kinked", a kink at every bump's edge, 3
    per 10 s) and with roll rates that jump ("jumps": the rates are not continuous, every
    polynomial rebuild is poor there, and the intervals around each jump get the quadratic
    rebuild on all six rates).  No error above the quadratic rebuild's plus the rounding
    allowance (car at 200 Hz: both at the floor, within 3e-14 m; jumps at 100 Hz: 0.01% to
    0.02% below it, where the flux-form fallback at the jumps was 0.4% above it on the
    attitude).  Below 100 Hz one error at least ten times smaller (measured: 0.002 to 0.04
    times).
    """
    c = _no_loss_case(name, rate)
    new = _errors(c)
    old = _errors(c, quadratic=True, monkeypatch=monkeypatch)
    ratios = dict(zip(KEYS, (new[k] / old[k] for k in KEYS), strict=True))
    for k in KEYS:
        assert new[k] <= old[k] + ROUNDING[k], (k, new[k], old[k])
    if rate < 100.0:
        assert min(ratios.values()) < 0.1, ratios


def test_streamed_windows_join_seamlessly_across_kinks():
    """Windows of 1 to 40 rows, cut anywhere, also next to kinks: integrating window by window
    (reading 11 rows ahead, carrying 13) agrees with one call to rounding."""
    d = AnalyticDrive(120.0, roll_power=4, precise=False)
    c = d.window(d.epochs(100.0))
    n = len(c["t"])
    whole = mech.integrate(c, {k: v[0] for k, v in c.items()})
    rng = np.random.default_rng(5)
    near = np.searchsorted(c["t"], d.breakpoints[:40])  # cuts at the kinks' intervals
    cuts = np.unique(
        np.concatenate([[0, 1, 2, 3], near, near + 1, np.cumsum(rng.integers(1, 40, 400))])
    )
    cuts = np.concatenate([cuts[cuts < n], [n]])
    chunks = [{k: v[a:b] for k, v in c.items()} for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    navs = list(mech.integrate_stream(chunks, {k: v[0] for k, v in c.items()}))
    assert [len(x.t) for x in navs] == list(np.diff(cuts))
    lat = np.concatenate([x.lat for x in navs])
    alt = np.concatenate([x.alt for x in navs])
    v = np.concatenate([x.v_ned for x in navs])
    q = np.concatenate([x.q for x in navs])
    assert np.max(np.abs(lat - whole.lat)) * 6.4e6 < 1e-8
    assert np.max(np.abs(alt - whole.alt)) < 1e-8
    assert np.max(np.abs(v - whole.v_ned)) < 1e-11
    assert np.max(np.abs(q - whole.q)) < 1e-14


def _jump_flags(c):
    """The intervals that the reference rebuild takes for rate jumps, over a whole record."""
    rows = integrator._rows(c)
    n = len(rows[0]) - 1
    t, f, w, dv, dth = (body._stencil_rows(a, 1, n) for a in rows)
    dv[:, body._BEHIND - 1] = dth[:, body._BEHIND - 1] = np.nan  # row 0 ends no interval
    jw = rebuild._rate_polynomials(w, dth, t)[2]
    jf = rebuild._rate_polynomials(f, dv, t)[2]
    return jw | jf, t[rebuild._CONTEXT + 2 : rebuild._CONTEXT + 2 + n]


def test_rate_jumps_are_told_from_kinks():
    """The jump detector: on roll rates that jump (sin pulses, 120 s at 100 Hz) it finds the
    jumps (measured: 42 of 44; two within a few intervals of each other make a run too long to
    be one), and it takes no kink for a jump (sin^4 roll pulses: C^2 kinks at the same
    instants)."""
    d = AnalyticDrive(120.0, roll_power=1, precise=False)
    flags, t_end = _jump_flags(d.window(d.epochs(100.0)))
    bp = d.breakpoints
    f_minus, w_minus = d.rates(bp - 1e-9)
    f_plus, w_plus = d.rates(bp + 1e-9)
    jumps = bp[np.abs(np.asarray(w_plus - w_minus, float)[:, 0]) > 1e-4]
    found = flags[np.searchsorted(t_end, jumps)]
    assert found.mean() > 0.9, (found.sum(), found.size)
    d = AnalyticDrive(120.0, roll_power=4, precise=False)
    for rate in (20.0, 100.0):
        assert not _jump_flags(d.window(d.epochs(rate)))[0].any()
