"""Tracking: noisy, late, intermittent position measurements and a Kalman filter.

Measurement model (:func:`measure`): once per MRI cycle, during the tracking phase, the
scanner images the body's position at the start of the cycle, ``z_k = x_k + σ ν_k``
(ν standard normal per axis); with probability ``p_drop`` the image is lost. A measurement
becomes available ``L`` cycles later (latency, whole cycles). No measurement is taken in a
propulsion phase. A tracker slower than the command (``image_every = n`` > 1: a camera beside
a held gradient) images cycles ``k = 0, n, 2n, …`` only; the filter predicts through the others.

Filter: a linear Kalman filter per body with state ``[position (dim), drift velocity
(dim)]`` and the constant-velocity model over one cycle ``T = TR``:

    x_{k+1} = F x_k + B u_k + w_k,   F = [[I, T I], [0, I]],   B = [[μ I], [0]]

``u_k = ∫ G dt`` over cycle k's propulsion phase [T·s/m] (the gradient the scanner actually
played, known to the console), ``μ`` the body's nominal magnetophoretic mobility [m/s per
T/m] (so ``μ u`` is the magnetic displacement of a cycle), the drift velocity is the flow
(plus sedimentation) the body is carried by, and ``w`` white-noise acceleration of spectral
density ``q``: ``Q = q [[T³/3 I, T²/2 I], [T²/2 I, T I]]``. ``H = [I, 0]``, ``R = σ² I``.
The predict/update equations are filterpy's (``KalmanFilter.predict``/``update`` with the
Joseph-form covariance update), so the batched kernel here reproduces filterpy to rounding
(tests check it).

Latency ``L`` is handled exactly: a *lagged* filter holds ``x̂_{k−L+1|k−L}``; each cycle it
is updated with the measurement that just arrived (``z_{k−L}``) and predicted with that
cycle's input; the *current* estimate is the lagged one predicted forward through the
``L`` most recent inputs (kept in a ring buffer).

Random numbers are a counter-based hash (SplitMix64 of ``key``, cycle counter and channel),
so a body's measurement noise depends only on its key and the cycle, never on how many
environments run in a batch: the single and vector environments see the same noise.

The kernels take the filter as named records (named tuples, one numba argument each, read
by field name at no cost): :class:`KFModel` (the matrices), :class:`KFIso` (the per-axis
model's scalars), :class:`MeasurementNoise` and :class:`Prior`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from pydantic import Field

from mrinav.config import Quantity, Record
from mrinav.jit import njit, njit_kernel


class TrackingConfig(Record):
    """Tracking and filter parameters. SI units."""

    noise_std: Quantity = Field(50e-6, ge=0.0, le=1.0)
    """Measurement noise σ per axis [m] (MRI position estimates: tens of µm to ~0.5 mm)."""
    latency_cycles: int = Field(1, ge=0, le=32)
    """Latency L [cycles] between imaging and the estimate reaching the controller."""
    dropout_probability: float = Field(0.05, ge=0.0, le=1.0)
    """Probability that a cycle's measurement is lost [-]; 1: no imaging at all (no tracker:
    the filter runs on its model and the known inputs alone)."""
    image_every: int = Field(1, ge=1, le=10_000)
    """Cycles between images n [-]: the tracker images cycles ``k = 0, n, 2n, …`` of an episode
    (each still lost with ``dropout_probability``); 1: every cycle (the MRI tracking phase)."""
    process_noise: Quantity = Field(1e-5, gt=0.0, le=1e6)
    """Spectral density q of the white-noise acceleration of the drift velocity [m²/s³]."""
    initial_position_std: Quantity = Field(300e-6, gt=0.0, le=1.0)
    """Prior position standard deviation per axis [m]."""
    initial_velocity_std: Quantity = Field(5e-3, gt=0.0, le=100.0)
    """Prior drift-velocity standard deviation per axis [m/s]."""


class KFModel(NamedTuple):
    """The filter matrices (float64, C-contiguous; ``KFModel(**kf_model(...))``)."""

    F: np.ndarray   #: [n, n] state transition
    B: np.ndarray   #: [n, dim] input matrix
    H: np.ndarray   #: [dim, n] measurement matrix
    Q: np.ndarray   #: [n, n] process noise covariance
    R: np.ndarray   #: [dim, dim] measurement noise covariance


class KFIso(NamedTuple):
    """The scalars of a per-axis model (:func:`isotropic_params`); ``cycle_time`` ≤ 0: the
    model has no per-axis structure (run the general filter)."""

    cycle_time: float       #: T [s]
    mobility: float         #: μ [m/s per T/m]
    process_noise: float    #: q [m²/s³]
    noise_variance: float   #: σ² [m²]


class MeasurementNoise(NamedTuple):
    """The measurement model's parameters (:func:`measure_one`)."""

    std: float              #: σ per axis [m]
    dropout: float          #: probability that a cycle's image is lost [-]
    every: int = 1          #: cycles between images n (images at cycles k ≡ 0 mod n) [-]


class Prior(NamedTuple):
    """The filter prior at reset (standard deviations per axis)."""

    position_std: float     #: [m]
    velocity_std: float     #: [m/s]


def kf_model(dim: int, cycle_time: float, mobility: float, process_noise: float, noise_std: float) -> dict:
    """The filter matrices ``{"F", "B", "H", "Q", "R"}`` (float64, see the module docstring;
    :class:`KFModel` is the kernels' record of them)."""
    eye = np.eye(dim)
    z = np.zeros((dim, dim))
    t = cycle_time
    F = np.block([[eye, t * eye], [z, eye]])
    B = np.vstack([mobility * eye, z])
    H = np.hstack([eye, z])
    q = process_noise
    Q = q * np.block([[t**3 / 3 * eye, t**2 / 2 * eye], [t**2 / 2 * eye, t * eye]])
    R = noise_std**2 * eye
    if noise_std == 0.0:
        R = 1e-30 * eye  # a perfect sensor: keep S invertible
    return {"F": F, "B": B, "H": H, "Q": Q, "R": R}


# ---------------------------------------------------------------------------------------
# Counter-based random numbers (kernel and NumPy twin)
# ---------------------------------------------------------------------------------------

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_C_COUNT = np.uint64(0xD1B54A32D192ED03)
_C_CHAN = np.uint64(0x8CB92BA72F3D8DD7)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0


@njit
def hash_uniform(key, counter, channel):
    """Uniform in (0, 1) from SplitMix64 of (key, counter, channel) (all uint64)."""
    z = key ^ (counter * _C_COUNT) ^ (channel * _C_CHAN)
    z = z + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return (float(z >> _S11) + 0.5) * _INV53


if numba.config.DISABLE_JIT:  # plain Python: NumPy scalars warn on the intended uint64 wrap-around
    _hash_uniform_py = hash_uniform

    def hash_uniform(key, counter, channel):  # noqa: F811
        with np.errstate(over="ignore"):
            return _hash_uniform_py(key, counter, channel)


@njit
def hash_normal(key, counter, channel):
    """Standard normal by Box–Muller from two hashed uniforms (channels 2c, 2c+1)."""
    c2 = channel * np.uint64(2)
    u1 = hash_uniform(key, counter, c2)
    u2 = hash_uniform(key, counter, c2 + np.uint64(1))
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def hash_uniform_ref(key, counter, channel):
    """NumPy twin of :func:`hash_uniform` (uint64 arrays broadcast)."""
    key, counter, channel = (np.asarray(v, dtype=np.uint64) for v in (key, counter, channel))
    z = key ^ (counter * _C_COUNT) ^ (channel * _C_CHAN)
    z = z + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return ((z >> _S11).astype(np.float64) + 0.5) * _INV53


def hash_normal_ref(key, counter, channel):
    """NumPy twin of :func:`hash_normal`."""
    c2 = np.asarray(channel, dtype=np.uint64) * np.uint64(2)
    u1 = hash_uniform_ref(key, counter, c2)
    u2 = hash_uniform_ref(key, counter, c2 + np.uint64(1))
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


# ---------------------------------------------------------------------------------------
# Measurements
# ---------------------------------------------------------------------------------------

#: Hash channels: per-axis noise uses channels 0..dim-1 (normals), dropout DROP_CHANNEL.
DROP_CHANNEL = 1000


@njit_kernel
def measure_one(x_true, key, counter, noise_std, p_drop, z_out):
    """One body's measurement of this cycle into ``z_out [dim]``; returns True if received."""
    for i in range(x_true.shape[0]):
        z_out[i] = x_true[i] + noise_std * hash_normal(key, counter, np.uint64(i))
    return hash_uniform(key, counter, np.uint64(DROP_CHANNEL)) >= p_drop


def imaged(k, every):
    """Whether cycle ``k`` of an episode is imaged by a tracker imaging every ``every`` cycles
    (scalar or array arithmetic: runs in NumPy and compiled, :data:`imaged_kernel`)."""
    return k % every == 0


imaged_kernel = njit(imaged)


def measure_ref(x_true, keys, counters, noise_std, p_drop):
    """NumPy twin of :func:`measure_one` for a batch: x_true [M, dim], keys, counters [M].

    Returns (z [M, dim], received [M] bool). The tracker's period (:func:`imaged`) is applied
    by the caller.
    """
    m, dim = x_true.shape
    ch = np.arange(dim, dtype=np.uint64)[None, :]
    z = x_true + noise_std * hash_normal_ref(keys[:, None], counters[:, None], ch)
    received = hash_uniform_ref(keys, counters, np.uint64(DROP_CHANNEL)) >= p_drop
    return z, received


# ---------------------------------------------------------------------------------------
# Kalman filter: kernels (one filter, in place) and the NumPy reference (batched)
# ---------------------------------------------------------------------------------------


@njit
def _mm(A, Bm, out):
    """out = A @ B (loops; no allocation; ``B.T`` for A @ Bᵀ)."""
    for i in range(A.shape[0]):
        for j in range(Bm.shape[1]):
            acc = 0.0
            for k in range(A.shape[1]):
                acc += A[i, k] * Bm[k, j]
            out[i, j] = acc


@njit
def _inverse(S, out, aug):
    """out = S⁻¹ by Gauss–Jordan elimination with partial pivoting (small d × d)."""
    d = S.shape[0]
    for i in range(d):
        for j in range(d):
            aug[i, j] = S[i, j]
            aug[i, d + j] = 1.0 if i == j else 0.0
    for c in range(d):
        piv = c
        for r in range(c + 1, d):
            if abs(aug[r, c]) > abs(aug[piv, c]):
                piv = r
        if piv != c:
            for j in range(2 * d):
                t = aug[c, j]
                aug[c, j] = aug[piv, j]
                aug[piv, j] = t
        inv_p = 1.0 / aug[c, c]
        for j in range(2 * d):
            aug[c, j] *= inv_p
        for r in range(d):
            if r != c:
                f = aug[r, c]
                if f != 0.0:
                    for j in range(2 * d):
                        aug[r, j] -= f * aug[c, j]
    for i in range(d):
        for j in range(d):
            out[i, j] = aug[i, d + j]


@njit
def kf_predict(x, P, F, B, u, Q, work):
    """filterpy ``KalmanFilter.predict(u)`` in place: ``x = Fx + Bu``, ``P = F P Fᵀ + Q``.

    ``work``: scratch [3, n, n] (see :func:`kf_work`).
    """
    n = x.shape[0]
    xw = work[2, 0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += F[i, j] * x[j]
        for k in range(u.shape[0]):
            acc += B[i, k] * u[k]
        xw[i] = acc
    for i in range(n):
        x[i] = xw[i]
    T = work[0]
    _mm(F, P, T)
    _mm(T, F.T, P)
    for i in range(n):
        for j in range(n):
            P[i, j] += Q[i, j]


@njit
def kf_update(x, P, z, H, R, work):
    """filterpy ``KalmanFilter.update(z)`` in place (Joseph-form covariance).

    ``y = z − Hx``, ``S = H P Hᵀ + R``, ``K = P Hᵀ S⁻¹``, ``x += K y``,
    ``P = (I − KH) P (I − KH)ᵀ + K R Kᵀ``. ``work``: scratch [3, n, n].
    """
    n, d = x.shape[0], z.shape[0]
    T1, T2, W = work[0], work[1], work[2]
    PHT = T1[:, :d]
    _mm(P, H.T, PHT)                        # P Hᵀ  [n, d]
    S = W[0:d, 0:d]
    _mm(H, PHT, S)
    for i in range(d):
        for j in range(d):
            S[i, j] += R[i, j]
    Sinv = W[d:2 * d, 0:d] if 2 * d <= n else W[0:d, d:2 * d]
    aug = T2[0:d, 0:2 * d] if 2 * d <= n else np.empty((d, 2 * d))
    _inverse(S, Sinv, aug)
    K = T2[:, :d]
    _mm(PHT, Sinv, K)                       # [n, d]
    y = W[0, d:2 * d] if 2 * d <= n else np.empty(d)   # innovation z − Hx (free part of W)
    for k in range(d):
        yk = z[k]
        for j in range(n):
            yk -= H[k, j] * x[j]
        y[k] = yk
    for i in range(n):
        acc = 0.0
        for k in range(d):
            acc += K[i, k] * y[k]
        x[i] += acc
    # IKH = I − K H into T1 (PHT no longer needed)
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(d):
                acc += K[i, k] * H[k, j]
            T1[i, j] = (1.0 if i == j else 0.0) - acc
    # K R Kᵀ first (uses K in T2 and R), kept in W
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for a in range(d):
                ka = 0.0
                for b in range(d):
                    ka += K[i, b] * R[b, a]
                acc += ka * K[j, a]
            W[i, j] = acc
    _mm(T1, P, T2)                          # (I − KH) P  (K no longer needed)
    _mm(T2, T1.T, P)                        # … (I − KH)ᵀ
    for i in range(n):
        for j in range(n):
            P[i, j] += W[i, j]


def kf_work(n: int) -> np.ndarray:
    """Scratch for :func:`kf_predict` / :func:`kf_update`: [3, n, n] float64."""
    return np.zeros((3, n, n))


@njit
def tracker_step(x_lag, P_lag, z_buf, ok_buf, u_buf, k, latency, u_new, z_new, ok_new, model, x_out, P_out):
    """:func:`tracker_step_work` with its own scratch (see there)."""
    tracker_step_work(x_lag, P_lag, z_buf, ok_buf, u_buf, k, latency, u_new, z_new, ok_new, model, x_out, P_out,
                      np.empty((3, x_lag.shape[0], x_lag.shape[0])))


@njit
def tracker_step_work(x_lag, P_lag, z_buf, ok_buf, u_buf, k, latency, u_new, z_new, ok_new, model, x_out, P_out,
                      work):
    """Advance one body's latency-aware filter by one cycle (in place).

    Parameters
    ----------
    x_lag [n], P_lag [n, n] : lagged estimate (see the module docstring), updated.
    z_buf [L+1, dim], ok_buf [L+1], u_buf [L+1, dim] : ring buffers, updated.
    k : int, this cycle's index (0 at reset).
    u_new [dim] : this cycle's input ∫G dt [T·s/m]; z_new [dim], ok_new : its measurement.
    model : :class:`KFModel`.
    x_out [n], P_out [n, n] : current estimate of the state at the start of cycle k+1.
    work [3, n, n] : scratch (:func:`kf_work`).
    """
    F, B, H, Q, R = model.F, model.B, model.H, model.Q, model.R
    nb = latency + 1
    slot = k % nb
    u_buf[slot, :] = u_new
    z_buf[slot, :] = z_new
    ok_buf[slot] = ok_new
    if k >= latency:
        j = (k - latency) % nb
        if ok_buf[j]:
            kf_update(x_lag, P_lag, z_buf[j], H, R, work)
        kf_predict(x_lag, P_lag, F, B, u_buf[j], Q, work)
    x_out[:] = x_lag
    P_out[:, :] = P_lag
    start = max(0, k - latency + 1)
    for t in range(start, k + 1):
        kf_predict(x_out, P_out, F, B, u_buf[t % nb], Q, work)


@njit
def tracker_batch(x_lag, P_lag, z_buf, ok_buf, u_buf, k, latency, u_new, z_new, ok_new, model, x_out, P_out):
    """:func:`tracker_step` for every body of every environment (one call per batch).

    Arrays carry leading axes [B, nb]; ``k [B]`` cycle indices, ``u_new [B, dim]`` (the
    same input for all bodies of an environment), ``z_new [B, nb, dim]``, ``ok_new [B, nb]``;
    ``model``: :class:`KFModel`.
    """
    F, B, H, Q, R = model.F, model.B, model.H, model.Q, model.R
    nbatch, nbod = x_lag.shape[0], x_lag.shape[1]
    n = x_lag.shape[2]
    work = np.empty((3, n, n))
    nbuf = latency + 1
    for b in range(nbatch):
        kb = k[b]
        for i in range(nbod):
            xl, Pl = x_lag[b, i], P_lag[b, i]
            slot = kb % nbuf
            u_buf[b, i, slot, :] = u_new[b]
            z_buf[b, i, slot, :] = z_new[b, i]
            ok_buf[b, i, slot] = ok_new[b, i]
            if kb >= latency:
                j = (kb - latency) % nbuf
                if ok_buf[b, i, j]:
                    kf_update(xl, Pl, z_buf[b, i, j], H, R, work)
                kf_predict(xl, Pl, F, B, u_buf[b, i, j], Q, work)
            xo, Po = x_out[b, i], P_out[b, i]
            xo[:] = xl
            Po[:, :] = Pl
            for t in range(max(0, kb - latency + 1), kb + 1):
                kf_predict(xo, Po, F, B, u_buf[b, i, t % nbuf], Q, work)


def isotropic_params(model) -> KFIso:
    """``KFIso(T, μ, q, σ²)`` if ``model`` (the :func:`kf_model` dict or a :class:`KFModel`)
    has the per-axis structure :func:`kf_model` builds (``F, B, H, Q, R`` = 2 × 2 blocks ⊗ I),
    else ``KFIso(-1, 0, 0, 0)``.

    With that structure and a block-isotropic covariance, the covariance stays
    ``P₂ ⊗ I`` (a measurement or a dropout hits all axes of a body at once), so
    :func:`tracker_batch_iso` can run the filter on the 2 × 2 block.
    """
    if isinstance(model, KFModel):
        model = model._asdict()
    F, B, H, Q, R = (np.asarray(model[k]) for k in "FBHQR")
    d = H.shape[0]
    t, mu, q, r = F[0, d], B[0, 0], Q[d, d] / max(F[0, d], 1e-300), R[0, 0]
    ref = kf_model(d, t, mu, q, np.sqrt(r))
    ok = all(np.allclose(ref[k], np.asarray(model[k]), rtol=1e-12, atol=0.0) for k in "FBHQ")
    ok = ok and np.allclose(R, r * np.eye(d), rtol=1e-12, atol=0.0)
    return KFIso(float(t), float(mu), float(q), float(r)) if ok else KFIso(-1.0, 0.0, 0.0, 0.0)


@njit_kernel
def _iso_predict(x, P, u, d, t, mu, q):
    """Block form of :func:`kf_predict` (P stored full, = P₂ ⊗ I)."""
    for k in range(d):
        x[k] += t * x[d + k] + mu * u[k]
    p00, p01, p10, p11 = P[0, 0], P[0, d], P[d, 0], P[d, d]
    f00, f01 = p00 + t * p10, p01 + t * p11
    n00 = f00 + t * f01 + q * t * t * t / 3.0
    n01 = f01 + q * t * t / 2.0
    n10 = p10 + t * p11 + q * t * t / 2.0
    n11 = p11 + q * t
    for k in range(d):
        P[k, k], P[k, d + k], P[d + k, k], P[d + k, d + k] = n00, n01, n10, n11


@njit_kernel
def _iso_update(x, P, z, d, r):
    """Block form of :func:`kf_update` (Joseph form; P stored full, = P₂ ⊗ I)."""
    p00, p01, p10, p11 = P[0, 0], P[0, d], P[d, 0], P[d, d]
    s = p00 + r
    k0, k1 = p00 / s, p10 / s
    for k in range(d):
        y = z[k] - x[k]
        x[k] += k0 * y
        x[d + k] += k1 * y
    a00, a01 = (1.0 - k0) * p00, (1.0 - k0) * p01
    a10, a11 = p10 - k1 * p00, p11 - k1 * p01
    n00 = a00 * (1.0 - k0) + r * k0 * k0
    n01 = a01 - a00 * k1 + r * k0 * k1
    n10 = a10 * (1.0 - k0) + r * k1 * k0
    n11 = a11 - a10 * k1 + r * k1 * k1
    for k in range(d):
        P[k, k], P[k, d + k], P[d + k, k], P[d + k, d + k] = n00, n01, n10, n11


@njit_kernel
def tracker_batch_iso(x_lag, P_lag, z_buf, ok_buf, u_buf, k, latency, u_new, z_new, ok_new, iso, x_out, P_out):
    """:func:`tracker_batch` for a per-axis model (``iso``: the :class:`KFIso` of :func:`isotropic_params`).

    Same results to rounding (tests compare it with the general kernel and filterpy);
    about 4× fewer operations at dim 2, 9× at dim 3.
    """
    nbatch, nbod, d = x_lag.shape[0], x_lag.shape[1], z_new.shape[2]
    n = x_lag.shape[2]
    t, mu, q, r = iso.cycle_time, iso.mobility, iso.process_noise, iso.noise_variance
    nbuf = latency + 1
    for b in range(nbatch):
        kb = k[b]
        for i in range(nbod):
            xl, Pl = x_lag[b, i], P_lag[b, i]
            slot = kb % nbuf
            for kk in range(d):  # element loops: a slice copy would need the allocating runtime
                u_buf[b, i, slot, kk] = u_new[b, kk]
                z_buf[b, i, slot, kk] = z_new[b, i, kk]
            ok_buf[b, i, slot] = ok_new[b, i]
            if kb >= latency:
                j = (kb - latency) % nbuf
                if ok_buf[b, i, j]:
                    _iso_update(xl, Pl, z_buf[b, i, j], d, r)
                _iso_predict(xl, Pl, u_buf[b, i, j], d, t, mu, q)
            xo, Po = x_out[b, i], P_out[b, i]
            for kk in range(n):
                xo[kk] = xl[kk]
                for jj in range(n):
                    Po[kk, jj] = Pl[kk, jj]
            for tt in range(max(0, kb - latency + 1), kb + 1):
                _iso_predict(xo, Po, u_buf[b, i, tt % nbuf], d, t, mu, q)


def kf_predict_ref(x, P, F, B, u, Q):
    """Batched NumPy predict: x [M, n], P [M, n, n], u [M, dim]. Returns (x, P)."""
    return x @ F.T + u @ B.T, F @ P @ F.T + Q


def kf_update_ref(x, P, z, H, R):
    """Batched NumPy update (Joseph form): z [M, dim]. Returns (x, P)."""
    y = z - x @ H.T
    PHT = P @ H.T
    S = H @ PHT + R
    K = PHT @ np.linalg.inv(S)
    x = x + np.einsum("mij,mj->mi", K, y)
    IKH = np.eye(x.shape[1]) - K @ H
    return x, IKH @ P @ np.swapaxes(IKH, 1, 2) + K @ R @ np.swapaxes(K, 1, 2)


def tracker_step_ref(x_lag, P_lag, z_buf, ok_buf, u_buf, k, latency, u_new, z_new, ok_new, model):
    """NumPy twin of :func:`tracker_step` for M bodies at the same cycle index ``k``.

    Arrays carry a leading batch axis [M, ...]; inputs are not modified; ``model``:
    :class:`KFModel`. Returns ``(x_lag, P_lag, z_buf, ok_buf, u_buf, x_out, P_out)``.
    """
    F, B, H, Q, R = model.F, model.B, model.H, model.Q, model.R
    nb = latency + 1
    z_buf, ok_buf, u_buf = z_buf.copy(), ok_buf.copy(), u_buf.copy()
    slot = k % nb
    u_buf[:, slot], z_buf[:, slot], ok_buf[:, slot] = u_new, z_new, ok_new
    x_lag, P_lag = x_lag.copy(), P_lag.copy()
    if k >= latency:
        j = (k - latency) % nb
        xu, Pu = kf_update_ref(x_lag, P_lag, z_buf[:, j], H, R)
        ok = ok_buf[:, j]
        x_lag = np.where(ok[:, None], xu, x_lag)
        P_lag = np.where(ok[:, None, None], Pu, P_lag)
        x_lag, P_lag = kf_predict_ref(x_lag, P_lag, F, B, u_buf[:, j], Q)
    x_out, P_out = x_lag, P_lag
    for t in range(max(0, k - latency + 1), k + 1):
        x_out, P_out = kf_predict_ref(x_out, P_out, F, B, u_buf[:, t % nb], Q)
    return x_lag, P_lag, z_buf, ok_buf, u_buf, x_out, P_out
