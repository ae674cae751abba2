"""Tracking: measurement statistics, the Kalman filter against filterpy, convergence, latency."""

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from mrinav.nav.tracking import (TrackingConfig, hash_normal, hash_normal_ref, hash_uniform, hash_uniform_ref,
                             KFModel, kf_model, measure_one, measure_ref, tracker_step, tracker_step_ref)


def test_hash_rng_statistics_and_twin():
    keys = np.arange(4000, dtype=np.uint64) * np.uint64(7919) + np.uint64(12345)
    cnt = np.full(4000, 17, dtype=np.uint64)
    u = hash_uniform_ref(keys, cnt, np.uint64(3))
    n = hash_normal_ref(keys, cnt, np.uint64(3))
    assert 0 < u.min() and u.max() < 1
    assert abs(u.mean() - 0.5) < 0.02 and abs(n.mean()) < 0.06 and abs(n.std() - 1) < 0.05
    for i in range(0, 4000, 397):
        assert hash_uniform(keys[i], cnt[i], np.uint64(3)) == u[i]
        assert hash_normal(keys[i], cnt[i], np.uint64(3)) == pytest.approx(n[i], rel=1e-14)


def test_measurement_noise_and_dropout_rate():
    m = 20000
    x = np.zeros((m, 2))
    keys = np.full(m, 99, dtype=np.uint64)
    cnt = np.arange(m, dtype=np.uint64)
    z, ok = measure_ref(x, keys, cnt, 1e-4, 0.2)
    assert z.std(axis=0) == pytest.approx([1e-4, 1e-4], rel=0.03)
    assert ok.mean() == pytest.approx(0.8, abs=0.01)
    zo = np.zeros(2)
    for i in range(0, m, 1999):
        assert measure_one(x[i], keys[i], cnt[i], 1e-4, 0.2, zo) == ok[i]
        np.testing.assert_allclose(zo, z[i], rtol=1e-13)


def _filterpy(model, x0, P0):
    n, d = model["F"].shape[0], model["H"].shape[0]
    kf = KalmanFilter(dim_x=n, dim_z=d, dim_u=d)
    kf.F, kf.B, kf.H, kf.Q, kf.R = (model[k].copy() for k in "FBHQR")
    kf.x = x0.reshape(n, 1).copy()
    kf.P = P0.copy()
    return kf


def _synthetic(dim, steps, seed, latency, p_drop, sigma):
    """A body drifting with a slowly varying velocity and pushed by known inputs."""
    rng = np.random.default_rng(seed)
    T, mob = 0.03, 0.05
    model = kf_model(dim, T, mob, 1e-6, sigma)
    chol = np.linalg.cholesky(model["Q"])
    x = np.zeros(2 * dim)
    x[dim] = 5e-3
    xs, us, zs, oks = [], [], [], []
    for _ in range(steps):
        u = rng.uniform(-1, 1, dim) * 0.04 * 0.015
        xs.append(x.copy())
        zs.append(x[:dim] + sigma * rng.standard_normal(dim))
        oks.append(rng.uniform() >= p_drop)
        us.append(u)
        x = model["F"] @ x + model["B"] @ u + chol @ rng.standard_normal(2 * dim)  # w ~ N(0, Q)
    return model, np.array(xs), np.array(us), np.array(zs), np.array(oks)


@pytest.mark.parametrize("dim,latency", [(2, 0), (2, 2), (3, 1)])
def test_batched_filter_equals_filterpy(dim, latency):
    model, xs, us, zs, oks = _synthetic(dim, 150, 1, latency, 0.2, 1e-4)
    n = 2 * dim
    x0 = np.zeros(n)
    P0 = np.diag([3e-4**2] * dim + [5e-3**2] * dim)
    kf = _filterpy(model, x0, P0)
    x_lag, P_lag = x0.copy(), P0.copy()
    zb, okb, ub = np.zeros((latency + 1, dim)), np.zeros(latency + 1, np.bool_), np.zeros((latency + 1, dim))
    xo, Po = np.zeros(n), np.zeros((n, n))
    # reference twin on a batch of 3 identical bodies
    R = dict(x=np.tile(x0, (3, 1)), P=np.tile(P0, (3, 1, 1)), zb=np.zeros((3, latency + 1, dim)),
             okb=np.zeros((3, latency + 1), bool), ub=np.zeros((3, latency + 1, dim)))
    kfm = KFModel(**model)
    for k in range(150):
        tracker_step(x_lag, P_lag, zb, okb, ub, k, latency, us[k], zs[k], oks[k], kfm, xo, Po)
        out = tracker_step_ref(R["x"], R["P"], R["zb"], R["okb"], R["ub"], k, latency,
                               np.tile(us[k], (3, 1)), np.tile(zs[k], (3, 1)), np.full(3, oks[k]), kfm)
        R["x"], R["P"], R["zb"], R["okb"], R["ub"], xr, Pr = out
        # filterpy: the lagged filter processes cycle j = k - latency
        j = k - latency
        if j >= 0:
            if oks[j]:
                kf.update(zs[j].reshape(dim, 1))
            kf.predict(u=us[j].reshape(dim, 1))
        fwd = _filterpy(model, kf.x.ravel(), kf.P)
        for t in range(max(0, j + 1), k + 1):
            fwd.predict(u=us[t].reshape(dim, 1))
        np.testing.assert_allclose(xo, fwd.x.ravel(), rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(Po, fwd.P, rtol=1e-9, atol=1e-22)
        np.testing.assert_allclose(xr[0], xo, rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(Pr[1], Po, rtol=1e-9, atol=1e-22)


def test_filter_converges_on_synthetic_track():
    dim, latency, sigma = 2, 1, 1e-4
    model, xs, us, zs, oks = _synthetic(dim, 400, 5, latency, 0.1, sigma)
    n = 2 * dim
    x_lag = np.zeros(n)
    P_lag = np.diag([1e-3**2] * dim + [1e-2**2] * dim)
    zb, okb, ub = np.zeros((2, dim)), np.zeros(2, np.bool_), np.zeros((2, dim))
    xo, Po = np.zeros(n), np.zeros((n, n))
    errs, sds = [], []
    kfm = KFModel(**model)
    for k in range(399):
        tracker_step(x_lag, P_lag, zb, okb, ub, k, latency, us[k], zs[k], oks[k], kfm, xo, Po)
        errs.append(xo[:dim] - xs[k + 1][:dim])
        sds.append(np.sqrt(np.diag(Po)[:dim]))
    errs, sds = np.array(errs), np.array(sds)
    # converged: later errors well below the prior and the raw measurement noise ...
    rms_late = np.sqrt(np.mean(errs[200:] ** 2))
    assert rms_late < sigma
    assert sds[-1].max() < 1e-3 / 10
    # better than the naive estimate "last received measurement" (late and noisy)
    last, naive = zs[0], []
    for k in range(399):
        j = k - latency
        if j >= 0 and oks[j]:
            last = zs[j]
        naive.append(last - xs[k + 1][:dim])
    assert rms_late < 0.7 * np.sqrt(np.mean(np.array(naive)[200:] ** 2))
    # ... and consistent with the filter's own covariance (normalised error ≈ 1)
    nees = np.mean((errs[200:] / sds[200:]) ** 2)
    assert 0.5 < nees < 2.0


def test_config_validation():
    from mrinav.config import ConfigError, load
    with pytest.raises(ConfigError, match="dropout_probability"):
        load(TrackingConfig, {"dropout_probability": 1.5})
    assert load(TrackingConfig, {"dropout_probability": 1.0}).dropout_probability == 1.0   # no tracker
    assert load(TrackingConfig, {"noise_std": "0.2 mm"}).noise_std == pytest.approx(2e-4)


@pytest.mark.parametrize("dim,latency", [(2, 1), (3, 2)])
def test_block_filter_equals_general_filter(dim, latency):
    from mrinav.nav.tracking import isotropic_params, tracker_batch, tracker_batch_iso
    model, xs, us, zs, oks = _synthetic(dim, 120, 3, latency, 0.25, 1e-4)
    iso = isotropic_params(model)
    assert iso[0] == pytest.approx(0.03)
    n, B, nb = 2 * dim, 3, 2
    P0 = np.diag([3e-4**2] * dim + [5e-3**2] * dim)
    st = [dict(x=np.zeros((B, nb, n)), P=np.tile(P0, (B, nb, 1, 1)), zb=np.zeros((B, nb, latency + 1, dim)),
               ok=np.zeros((B, nb, latency + 1), np.bool_), ub=np.zeros((B, nb, latency + 1, dim)),
               xo=np.zeros((B, nb, n)), Po=np.zeros((B, nb, n, n))) for _ in range(2)]
    kfm = KFModel(**model)
    rng = np.random.default_rng(0)
    for k in range(120):
        kk = np.full(B, k, np.int64)
        u = np.tile(us[k], (B, 1))
        z = np.tile(zs[k], (B, nb, 1)) + rng.normal(0, 1e-5, (B, nb, dim))
        ok = rng.uniform(size=(B, nb)) > 0.3
        a, b = st
        tracker_batch(a["x"], a["P"], a["zb"], a["ok"], a["ub"], kk, latency, u, z, ok, kfm, a["xo"], a["Po"])
        tracker_batch_iso(b["x"], b["P"], b["zb"], b["ok"], b["ub"], kk, latency, u, z, ok, iso, b["xo"], b["Po"])
        np.testing.assert_allclose(b["xo"], a["xo"], rtol=1e-11, atol=1e-16)
        np.testing.assert_allclose(b["Po"], a["Po"], rtol=1e-11, atol=1e-24)
    # a model without the per-axis structure is recognised as such
    m2 = dict(model)
    m2["R"] = np.diag(np.arange(1, dim + 1) * 1e-8)
    assert isotropic_params(m2)[0] < 0
