"""The reference filter's further IMU error blocks against independent derivations: a bias that
is a sum of first-order Gauss-Markov components (``bias_components``), a gyro g-sensitivity
(``g_sensitivity``) and the responses to f^2 (``nonlinearity``, ``g2_sensitivity``), each
injected here into the IMU table by the test's own recursion and read by the filter through
the IMU parameters (``imusim.sensors.imu.resolve_imu``) as a generator exposing them would give
them."""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

import imusim
import imusim.sensors.imu as imu_pkg
from imusim.analysis import filter as flt
from imusim.analysis.filter.model import ProcessModel, series_discretize, state_layout
from imusim.analysis.filter.params import FilterError, Sensors, Triad
from imusim.analysis.score import score as sc

ROOT = Path(__file__).resolve().parents[1]
RATE_HZ = 20.0


@functools.cache
def _car():
    p = yaml.safe_load((ROOT / "trajectories" / "car.yaml").read_text())
    p["gnss"]["rate_hz"] = 1
    p.pop("odometer")
    p.pop("baro")
    # The HG4930 with its bias instability as one Gauss-Markov bias, as the preset had it before
    # its flicker floor: the components the tests add are then the only further ones.
    gm = {"bias_instability_tau_s": 300.0}
    p["imu"] = {
        "grade": "tactical",
        "accelerometer": {"bias_instability_ug": 25.0, "flicker_bias_instability_ug": 0.0, **gm},
        "gyroscope": {
            "bias_instability_deg_per_h": 0.25,
            "flicker_bias_instability_deg_per_h": 0.0,
            **gm,
        },
    }
    return p


def _triad(extra_sigma, extra_tau):
    z = np.zeros(3)
    return Triad(
        white=z, gm_sigma=z, gm_tau=np.full(3, np.inf), gm_initial_var=z, turn_on=z,
        random_walk=z, E=np.zeros((3, 3)), fixed=False, range=None,
        extra_sigma=np.asarray(extra_sigma, float), extra_tau=np.asarray(extra_tau, float),
        extra_initial_var=np.asarray(extra_sigma, float) ** 2,
    )  # fmt: skip


def test_sum_of_gauss_markov_components_keeps_its_autocovariance():
    """A synthetic triad with three components: over any lag dt the discretized bias states
    hold the stationary variance and the sum's autocovariance sum_i sigma_i^2 exp(-dt / tau_i),
    and the increment's variance 2 sum_i sigma_i^2 (1 - exp(-dt / tau_i)) (closed forms)."""
    sig = np.array([[1e-3, 2e-3, 3e-3], [4e-4, 5e-4, 6e-4], [2e-4, 2e-4, 2e-4]])
    tau = np.array([[3.0, 5.0, 7.0], [60.0, 80.0, 100.0], [900.0, 1200.0, 1500.0]])
    acc = _triad(sig, tau)
    s = Sensors(acc=acc, gyro=_triad(np.zeros((0, 3)), np.zeros((0, 3))), imu_rate_hz=100.0)
    lay = state_layout(ka=3)
    assert lay.names[15:18] == ("b_a_gm1_x", "b_a_gm1_y", "b_a_gm1_z")
    model = ProcessModel.build(lay, s)
    sl = lay.get("ba_gm")
    F = np.diag(model.rates)[sl, sl]
    W = model.Qc[12:, 12:][: sl.stop - 15, : sl.stop - 15][sl.start - 15 :, sl.start - 15 :]
    P = np.diag(acc.extra_initial_var.ravel())
    ones = np.tile(np.eye(3), 3)  # the total bias per axis: the sum of the components
    for dt in (0.01, 1.0, 30.0, 1000.0):
        Phi, Q = series_discretize(F, W, dt)
        assert np.allclose(Phi @ P @ Phi.T + Q, P, rtol=1e-12, atol=1e-22)
        lag = np.diag(ones @ Phi @ P @ ones.T)
        assert np.allclose(lag, (sig**2 * np.exp(-dt / tau)).sum(0), rtol=1e-12)
        inc = np.diag(ones @ ((Phi - np.eye(9)) @ P @ (Phi - np.eye(9)).T + Q) @ ones.T)
        assert np.allclose(inc, (2 * sig**2 * (1 - np.exp(-dt / tau))).sum(0), rtol=1e-9)


def _with(monkeypatch, **extra):
    """resolve_imu as a generator exposing the terms ``extra`` (per sensor) would give it."""
    orig = imu_pkg.resolve_imu

    def widen(p, more):
        """p as a TriadParams with the fields ``more`` added (default None)."""
        if not more:
            return p
        have = {f.name for f in dataclasses.fields(p)}
        p = dataclasses.replace(p, **{k: v for k, v in more.items() if k in have})
        new = {k: v for k, v in more.items() if k not in have}
        if not new:
            return p
        wider = dataclasses.make_dataclass(
            "WiderTriadParams",
            [(k, object, dataclasses.field(default=None)) for k in new],
            bases=(type(p),),
            frozen=True,
        )
        return wider(**{f.name: getattr(p, f.name) for f in dataclasses.fields(p)}, **new)

    def resolve(*a, **k):
        out = orig(*a, **k)
        return SimpleNamespace(
            accelerometer=widen(out.accelerometer, extra.get("accelerometer")),
            gyroscope=widen(out.gyroscope, extra.get("gyroscope")),
        )

    monkeypatch.setattr(imu_pkg, "resolve_imu", resolve)


@functools.cache
def _base(seed):
    return imusim.simulate(copy.deepcopy(_car()), seed=seed, rate_hz=RATE_HZ, duration_s=60.0)


@functools.cache
def _turning(seed):
    """The car of :func:`_base` on 56 s of turns both ways at 18 deg/s (its first minute has
    none)."""
    p = copy.deepcopy(_car())
    p["initial"]["speed_mps"] = 10.0
    turn = lambda deg: {"turn": {"angle_deg": deg, "rate_dps": 18}}  # noqa: E731
    straight = {"straight": {"duration_s": 8}}
    p["segments"] = [straight, turn(90), straight, turn(-180), straight, turn(90), straight]
    p["gnss"].pop("outages", None)  # they lie beyond these 56 s
    return imusim.simulate(p, seed=seed, rate_hz=RATE_HZ)


def _add_to(ds, rate_col, inc_col, values):
    """A copy of the dataset with an error (n, 3) added to the rate samples and its trapezoid
    to the increments."""
    imu = ds.imu.copy()
    ds = dataclasses.replace(ds, imu=imu)
    dt = np.diff(imu["t"].to_numpy())[:, None]
    inc = np.vstack([np.zeros((1, 3)), 0.5 * dt * (values[1:] + values[:-1])])
    for j, a in enumerate("xyz"):
        imu[f"{rate_col}_{a}"] = imu[f"{rate_col}_{a}"].to_numpy() + values[:, j]
        imu[f"{inc_col}_{a}"] = imu[f"{inc_col}_{a}"].to_numpy() + inc[:, j]
    return ds


def _gm_sum(rng, sig, tau, t):
    """The exact AR(1) recursion of each component from its stationary distribution, summed."""
    dt = np.diff(t)
    out = np.zeros((len(t), 3))
    for s_c, t_c in zip(sig, tau, strict=True):
        b = s_c * rng.standard_normal(3)
        out[0] += b
        for k, h in enumerate(dt, start=1):
            phi = np.exp(-h / t_c)
            b = phi * b + s_c * np.sqrt(1 - phi**2) * rng.standard_normal(3)
            out[k] += b
    return out


def _nees(ds):
    """The mean NEES of velocity and attitude after the first 10 s, and the solution."""
    sol = flt.run_filter(ds)
    res = sc.score(ds, sol)
    keep = res.t >= 10.0
    return {b: float(res.nees[b][keep].mean()) for b in ("v", "att")}, sol


def test_further_gauss_markov_components_are_states_and_keep_the_filter_consistent(monkeypatch):
    sig = ((2e-2, 2e-2, 2e-2), (3e-3, 3e-3, 3e-3))  # m/s^2: 2 mg at 5 s, 0.3 mg at 300 s
    tau = ((5.0, 5.0, 5.0), (300.0, 300.0, 300.0))
    runs, added = [], []
    for seed in (3, 4):
        t = _base(seed).imu["t"].to_numpy()
        bias = _gm_sum(np.random.default_rng(seed), sig, tau, t)
        runs.append(_add_to(_base(seed), "f", "dv", bias))
        added.append(bias)
    unmodelled = [_nees(ds)[0]["v"] for ds in runs]
    _with(monkeypatch, accelerometer={"bias_components": tuple(zip(sig, tau, strict=True))})
    scored = [_nees(ds) for ds in runs]
    modelled = [nees["v"] for nees, _ in scored]
    sol = scored[0][1]
    assert [n for n in sol.attrs["states"] if n.startswith("b_a_gm")] == [
        f"b_a_gm{c}_{a}" for c in (1, 2) for a in "xyz"
    ]
    # The total bias written (every component and the turn-on part) and its sigma against the
    # truth's bias plus the added components.
    k = np.searchsorted(runs[0].imu["t"].to_numpy(), sol["t"].to_numpy())
    t_truth = runs[0].truth["t"].to_numpy()
    for j, a in enumerate("xyz"):
        true = np.interp(sol["t"], t_truth, runs[0].truth[f"b_a_{a}"]) + added[0][k, j]
        z = (sol[f"b_a_{a}"] - true) / sol[f"sigma_b_a_{a}"]
        assert np.mean(np.abs(z) < 3.0) > 0.9, (a, np.abs(z).max())
    # Two runs of 50 s: each mean NEES of 3 dof is near 3 (its scatter over a run is well
    # inside [1, 6]); left out, the 2 mg bias makes the velocity far overconfident.
    assert all(1.0 < v < 6.0 for v in modelled), modelled
    assert all(u > 3 * m for u, m in zip(unmodelled, modelled, strict=True)), (unmodelled, modelled)


def test_gyro_g_sensitivity_is_a_state_block(monkeypatch):
    """G f^b with G drawn per element from its 1-sigma: modelled, the attitude NEES stays near
    3; left out, the 1e-4 rad/s per m/s^2 on gravity's 9.8 m/s^2 tilts the solution."""
    sigma = np.full((3, 3), 1e-4)
    runs = []
    for seed in (3, 4):
        G = sigma * np.random.default_rng(seed + 10).standard_normal((3, 3))
        f = _base(seed).imu[["f_x", "f_y", "f_z"]].to_numpy()
        runs.append(_add_to(_base(seed), "w", "dtheta", f @ G.T))
    unmodelled = [_nees(ds)[0]["att"] for ds in runs]
    _with(monkeypatch, gyroscope={"g_sensitivity": tuple(map(tuple, sigma))})
    scored = [_nees(ds) for ds in runs]
    modelled = [nees["att"] for nees, _ in scored]
    assert sum(n.startswith("G_g_") for n in scored[0][1].attrs["states"]) == 9
    assert all(1.0 < a < 6.0 for a in modelled), modelled
    assert all(u > 3 * m for u, m in zip(unmodelled, modelled, strict=True)), (unmodelled, modelled)


def test_responses_to_the_specific_force_squared_are_state_blocks(monkeypatch):
    """The accelerometers' nonlinearity K2_i f_i^2 and the gyros' g^2-sensitivity G2_ij f_j^2,
    each drawn per element from its 1-sigma and added by the test: modelled, the NEES of the
    block they move stays near 3; left out, they make it far overconfident: the horizontal
    accelerometers' 8 mg and the gyros' 400 deg/h at the drive's 2 m/s^2 (their response to
    gravity would look like a bias, so the test leaves it out)."""
    k2 = np.array([2e-2, 2e-2, 0.0])  # 1 / (m/s^2)
    g2 = np.array([[5e-4, 5e-4, 0.0]] * 3)  # rad/s per (m/s^2)^2
    for col, inc, sensor, block, extra, values in (
        ("f", "dv", "accelerometer", "v", {"nonlinearity": tuple(k2)},
         lambda f, rng: f**2 * (k2 * rng.standard_normal(3))),
        ("w", "dtheta", "gyroscope", "att", {"g2_sensitivity": tuple(map(tuple, g2))},
         lambda f, rng: f**2 @ (g2 * rng.standard_normal((3, 3))).T),
    ):  # fmt: skip
        runs = []
        for seed in (3, 4):
            f = _base(seed).imu[["f_x", "f_y", "f_z"]].to_numpy()
            runs.append(_add_to(_base(seed), col, inc, values(f, np.random.default_rng(seed))))
        with monkeypatch.context() as m:
            unmodelled = [_nees(ds)[0][block] for ds in runs]
            base = imu_pkg.resolve_imu("tactical", None, None)
            have = dict(getattr(base, sensor).extra)
            _with(m, **{sensor: {"extra": {**have, **extra}}})
            scored = [_nees(ds) for ds in runs]
        modelled = [nees[block] for nees, _ in scored]
        prefix = "K2_a_" if sensor == "accelerometer" else "G2_g_"
        assert sum(n.startswith(prefix) for n in scored[0][1].attrs["states"]) == len(
            np.flatnonzero(np.diag(k2) if sensor == "accelerometer" else g2)
        )
        assert all(1.0 < a < 6.0 for a in modelled), (sensor, modelled)
        assert all(u > 3 * m for u, m in zip(unmodelled, modelled, strict=True)), (
            sensor, unmodelled, modelled,
        )  # fmt: skip


def test_gyro_nonlinearity_is_a_state_block(monkeypatch):
    """K2g_i w_i^2 at its 1-sigma, one way and the other, added by the test: modelled, the
    attitude NEES stays near 3; left out, the yaw gyro's 0.02 / (rad/s) on the drive's turns
    (0.31 rad/s: 400 deg/h) makes it far overconfident."""
    k2g = np.array([0.0, 0.0, 2e-2])  # 1 / (rad/s)
    runs = []
    for seed, sign in ((3, 1.0), (4, -1.0)):
        w = _turning(seed).imu[["w_x", "w_y", "w_z"]].to_numpy()
        runs.append(_add_to(_turning(seed), "w", "dtheta", w**2 * (sign * k2g)))
    unmodelled = [_nees(ds)[0]["att"] for ds in runs]
    base = imu_pkg.resolve_imu("tactical", None, None)
    _with(monkeypatch, gyroscope={"extra": {**base.gyroscope.extra, "nonlinearity": tuple(k2g)}})
    scored = [_nees(ds) for ds in runs]
    modelled = [nees["att"] for nees, _ in scored]
    assert [n for n in scored[0][1].attrs["states"] if n.startswith("K2_g_")] == ["K2_g_z"]
    assert all(1.0 < a < 6.0 for a in modelled), modelled
    assert all(u > 3 * m for u, m in zip(unmodelled, modelled, strict=True)), (unmodelled, modelled)


def test_gyro_scale_factor_g_sensitivity_is_a_state_block(monkeypatch):
    """w_i S_ij f_j with S_zy at its 1-sigma, one way and the other: in the turns the yaw rate
    times the lateral force (v w^2, one sign both ways: 0.31 rad/s x 3.1 m/s^2) is 2e-3 rad/s.
    Modelled, the attitude NEES stays near 3; left out, far overconfident. (S_zz on gravity
    would look like a scale factor, which the states of E_g take.)"""
    S = np.zeros((3, 3))
    S[2, 1] = 2e-3  # 1 / (m/s^2)
    runs = []
    for seed, sign in ((3, 1.0), (4, -1.0)):
        ds = _turning(seed)
        w = ds.imu[["w_x", "w_y", "w_z"]].to_numpy()
        f = ds.imu[["f_x", "f_y", "f_z"]].to_numpy()
        runs.append(_add_to(ds, "w", "dtheta", w * (f @ (sign * S).T)))
    unmodelled = [_nees(ds)[0]["att"] for ds in runs]
    base = imu_pkg.resolve_imu("tactical", None, None)
    more = {"scale_factor_g_sensitivity": tuple(map(tuple, S))}
    _with(monkeypatch, gyroscope={"extra": {**base.gyroscope.extra, **more}})
    scored = [_nees(ds) for ds in runs]
    modelled = [nees["att"] for nees, _ in scored]
    assert [n for n in scored[0][1].attrs["states"] if n.startswith("S_g_")] == ["S_g_zy"]
    assert all(1.0 < a < 6.0 for a in modelled), modelled
    assert all(u > 3 * m for u, m in zip(unmodelled, modelled, strict=True)), (unmodelled, modelled)


def test_compensation_inverts_the_acceleration_effects_exactly():
    """The part's chain, f_out = (I + E_a)(f + K2 f^2) + b_a and w_out = (I + E_g)(w + G f +
    G2 f^2 + K2g w^2 + w S f) + b_g (docs/imu-physics.md), written out here on random samples: with
    every term known the filter's compensation gives back f and w to rounding, and the
    increments less the trapezoid of the non-linear terms."""
    from imusim.analysis.filter.mechanize import Estimate, _compensated

    rng = np.random.default_rng(7)
    n, dt = 50, 0.01
    f = rng.normal(0.0, 3.0, (n, 3)) + [0.0, 0.0, -9.8]
    w = rng.normal(0.0, 0.5, (n, 3))
    Ea, Eg = rng.normal(0, 1e-2, (3, 3)), rng.normal(0, 1e-2, (3, 3))
    k2, G, G2 = rng.normal(0, 3e-3, 3), rng.normal(0, 1e-3, (3, 3)), rng.normal(0, 1e-4, (3, 3))
    ba, bg = rng.normal(0, 0.1, 3), rng.normal(0, 0.01, 3)
    k2g, S = rng.normal(0, 1e-2, 3), rng.normal(0, 1e-3, (3, 3))
    f_s = f + k2 * f**2
    w_s = w + f @ G.T + f**2 @ G2.T + k2g * w**2 + w * (f @ S.T)
    trap = lambda x: 0.5 * dt * (x[1:] + x[:-1])  # noqa: E731
    imu = {
        "t": dt * np.arange(n),
        "f": f_s @ (np.eye(3) + Ea).T + ba,
        "w": w_s @ (np.eye(3) + Eg).T + bg,
        "dv": np.vstack([np.zeros(3), (trap(f_s) @ (np.eye(3) + Ea).T) + ba * dt]),
        "dtheta": np.vstack([np.zeros(3), (trap(w_s) @ (np.eye(3) + Eg).T) + bg * dt]),
    }
    est = Estimate(lat=0.0, lon=0.0, alt=0.0, v=np.zeros(3), q=np.array([1.0, 0, 0, 0]),
                   ba_on=ba, bg_on=bg, Ea=Ea, Eg=Eg, Gg=G, Na=np.diag(k2), Ng=G2,
                   Nw=np.diag(k2g), Sg=S)  # fmt: skip
    inf = np.full(3, np.inf)
    none = (np.zeros((0, 3)), np.zeros((0, 3)))
    w_c, dth_c, f_c, dv_c = _compensated(est, imu, 0, n - 1, inf, inf, none)
    np.testing.assert_allclose(f_c, f, rtol=0, atol=1e-12)
    np.testing.assert_allclose(w_c, w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dv_c, trap(f), rtol=0, atol=1e-13)
    np.testing.assert_allclose(dth_c, trap(w), rtol=0, atol=1e-13)


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        ({"gyroscope": {"bias_components": (((1e-5,) * 3, (0.0, 10.0, 10.0)),)}}, "tau"),
        ({"gyroscope": {"bias_components": ((1e-5, 2e-5, 3e-5),)}}, "pair"),
        ({"accelerometer": {"g_sensitivity": ((1e-4,) * 3,) * 3}}, "gyroscope only"),
        ({"gyroscope": {"g_sensitivity": ((math.nan,) * 3,) * 3}}, "not finite"),
        ({"gyroscope": {"temperature_coefficient": 1e-5}}, "temperature_coefficient = 1e-05"),
    ],
)
def test_terms_the_filter_cannot_model_are_refused(monkeypatch, extra, words):
    ds = _base(3)
    _with(monkeypatch, **extra)
    with pytest.raises(FilterError, match=words) as info:
        flt.run_filter(ds)
    assert "\n" not in str(info.value)
