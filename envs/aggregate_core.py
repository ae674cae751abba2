"""The parts of ``mrinav/Aggregate-v0`` around the simulator: stimuli, tracking, clusters, guard.

- :data:`STIMULI` and :func:`field_command` — what the action commands, per field source:
  ``scanner`` (B0 fixed in magnitude and direction; the gradient coils only), ``direction``
  (B0 at a fixed magnitude turned by the action, plus a gradient: a rotatable magnet, the
  layout of ``Aggregate-v0`` since v0 — not a clinical scanner) and ``electromagnet`` (a
  pre-assembly electromagnet: field magnitude, direction and gradient).
- :class:`AggregateTracking` and :class:`Tracker` — imaging of the sphere positions with
  noise, latency and dropouts, and a per-coordinate Kalman filter (random-walk model) whose
  estimates are what the observation shows (the true state only with ``privileged=True``).
- :func:`cluster_stats` — compiled bond-graph clusters (twin: :func:`mrinav.analysis.clusters`).
- :class:`FieldGuard` — every commanded field passes the engine's step guard
  (:func:`mrinav.dem.guard.check_step`): the step is kept, sub-stepped or refused with the
  guard's message.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from mrinav.config import ConfigError
from mrinav.jit import njit

#: Field sources an action can command (see :func:`field_command`).
STIMULI = ("scanner", "direction", "electromagnet")


def action_size(stimuli: str, dim: int) -> int:
    """Length of the action vector for ``stimuli`` in ``dim`` dimensions."""
    angles = 1 if dim == 2 else 2
    return {"scanner": dim, "direction": angles + dim, "electromagnet": 1 + angles + dim}[stimuli]


def physical_gradient(u: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The symmetric (curl-free), traceless (divergence-free) gradient tensor ``G`` [T/m]
    with ``G u = g`` for the unit field direction ``u`` [3] and ``g`` [3] T/m, so that the force
    on a moment ``m u`` is ``(m·∇)B = m G u = m g``:
    ``G = u gᵀ + g uᵀ − (u·g) u uᵀ − ((u·g)/2)(I − u uᵀ)``."""
    ug = float(u @ g)
    uu = np.outer(u, u)
    return np.outer(u, g) + np.outer(g, u) - ug * uu - 0.5 * ug * (np.eye(3) - uu)


def field_command(action, stimuli: str, dim: int, b_max: float, b0_fixed, max_gradient: float):
    """``(B0 [3] T, G [3, 3] T/m)`` commanded by ``action`` (clipped to [−1, 1]).

    - ``scanner``: ``B0 = b0_fixed`` (the scanner's, fixed in magnitude and direction);
      ``a`` [dim] is the gradient of ``B_along-B0`` per axis as a fraction of ``max_gradient``.
    - ``direction``: ``|B0| = b_max``; the direction is the in-plane angle ``π/2 · a₀`` from x
      (2-D) or polar and azimuthal angles ``π/2 · a₀``, ``π · a₁`` (3-D); then the gradient.
    - ``electromagnet``: ``|B0| = b_max (a₀ + 1)/2`` (0 to ``b_max``), then the angles and the
      gradient as ``direction``.
    """
    a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
    if stimuli == "scanner":
        b0 = np.asarray(b0_fixed, dtype=float)
        nb = float(np.linalg.norm(b0))
        u = b0 / nb if nb > 0 else np.array([1.0, 0.0, 0.0])
        g = np.zeros(3)
        g[:dim] = a[:dim] * max_gradient
        return b0.copy(), physical_gradient(u, g)
    mag = b_max
    if stimuli == "electromagnet":
        mag = b_max * 0.5 * (a[0] + 1.0)
        a = a[1:]
    if dim == 2:
        th = 0.5 * np.pi * a[0]
        u = np.array([np.cos(th), np.sin(th), 0.0])
        g = np.zeros(3)
        g[:2] = a[1:3] * max_gradient
    else:
        th, ph = 0.5 * np.pi * a[0], np.pi * a[1]
        u = np.array([np.cos(th), np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph)])
        g = a[2:5] * max_gradient
    return mag * u, physical_gradient(u, g)


STIMULI_CODES = {name: i for i, name in enumerate(STIMULI)}


@njit
def field_command_kernel(action, stimuli, dim, b_max, b0_fixed, max_gradient, b0_out, g_out):
    """Compiled twin of :func:`field_command` (``stimuli`` its index in :data:`STIMULI`):
    writes ``b0_out`` [3] T and ``g_out`` [3, 3] T/m."""
    na = action.shape[0]
    a = np.empty(na)
    for i in range(na):
        a[i] = min(1.0, max(-1.0, action[i]))
    u = np.zeros(3)
    g = np.zeros(3)
    if stimuli == 0:
        nb = math.sqrt(b0_fixed[0] ** 2 + b0_fixed[1] ** 2 + b0_fixed[2] ** 2)
        for k in range(3):
            b0_out[k] = b0_fixed[k]
            u[k] = b0_fixed[k] / nb if nb > 0 else (1.0 if k == 0 else 0.0)
        for k in range(dim):
            g[k] = a[k] * max_gradient
    else:
        mag = b_max
        o = 0
        if stimuli == 2:
            mag = b_max * 0.5 * (a[0] + 1.0)
            o = 1
        if dim == 2:
            th = 0.5 * math.pi * a[o]
            u[0] = math.cos(th)
            u[1] = math.sin(th)
            g[0] = a[o + 1] * max_gradient
            g[1] = a[o + 2] * max_gradient
        else:
            th = 0.5 * math.pi * a[o]
            ph = math.pi * a[o + 1]
            u[0] = math.cos(th)
            u[1] = math.sin(th) * math.cos(ph)
            u[2] = math.sin(th) * math.sin(ph)
            for k in range(3):
                g[k] = a[o + 2 + k] * max_gradient
        for k in range(3):
            b0_out[k] = mag * u[k]
    ug = u[0] * g[0] + u[1] * g[1] + u[2] * g[2]
    for i in range(3):
        for j in range(3):
            uu = u[i] * u[j]
            eye = 1.0 if i == j else 0.0
            g_out[i, j] = u[i] * g[j] + g[i] * u[j] - ug * uu - 0.5 * ug * (eye - uu)


# ---------------------------------------------------------------------------------------
# Clusters (compiled; twin: mrinav.analysis.clusters)
# ---------------------------------------------------------------------------------------


@njit
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit
def cluster_stats(pos, rad, tol, dim, labels, counts, centre):
    """Bond-graph clusters over all pairs: a bond is a centre distance ≤ (a_i + a_j)(1 + tol).

    Writes ``labels`` [N] (0, 1, … in the order of each cluster's smallest member, as
    :func:`mrinav.analysis.cluster_labels`) and ``counts`` [N] (size of cluster c in
    ``counts[c]``); returns ``(n_clusters, largest)`` — the largest cluster's label (the first
    of equal ones, as ``argmax``).
    """
    n = pos.shape[0]
    parent = np.arange(n)
    for i in range(n):
        for j in range(i + 1, n):
            d2 = 0.0
            for k in range(dim):
                r = pos[i, k] - pos[j, k]
                d2 += r * r
            s = (rad[i] + rad[j]) * (1.0 + tol)
            if d2 <= s * s:
                ri = _find(parent, i)
                rj = _find(parent, j)
                if ri != rj:
                    if ri < rj:
                        parent[rj] = ri
                    else:
                        parent[ri] = rj
    root_label = np.full(n, -1)
    nc = 0
    for i in range(n):
        counts[i] = 0
    for i in range(n):
        r = _find(parent, i)
        if root_label[r] < 0:
            root_label[r] = nc
            nc += 1
        labels[i] = root_label[r]
        counts[labels[i]] += 1
    big = 0
    for c in range(nc):
        if counts[c] > counts[big]:
            big = c
    vol = 0.0
    for k in range(3):
        centre[k] = 0.0
    for i in range(n):
        if labels[i] == big:
            w = rad[i] * rad[i] * rad[i]
            vol += w
            for k in range(min(3, pos.shape[1])):
                centre[k] += w * pos[i, k]
    for k in range(3):
        centre[k] /= vol
    return nc, big


class Clusters:
    """Cluster measures of a configuration (``pos`` [N, ≥dim] m): largest cluster's fraction,
    its volume-weighted centre [3] m, cluster count, number-average size ⟨N⟩ (free spheres
    count as clusters of 1)."""

    def __init__(self, radius: np.ndarray, dim: int, tol: float):
        self.radius = np.ascontiguousarray(radius, dtype=np.float64)
        self.vol = self.radius ** 3
        self.dim = int(dim)
        self.tol = float(tol)
        n = self.radius.shape[0]
        self.labels = np.zeros(n, dtype=np.int64)
        self.counts = np.zeros(n, dtype=np.int64)
        self.centre = np.zeros(3)

    def __call__(self, pos):
        p = np.ascontiguousarray(pos, dtype=np.float64)
        nc, big = cluster_stats(p, self.radius, self.tol, self.dim, self.labels, self.counts, self.centre)
        n = self.radius.shape[0]
        return self.counts[big] / n, self.centre.copy(), int(nc), n / nc


# ---------------------------------------------------------------------------------------
# Tracking
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AggregateTracking:
    """Imaging of the spheres and the filter (lengths in units of the mean radius a).

    Once per environment step the positions are imaged, ``z = x + σ ν`` per coordinate
    (ν standard normal), each image lost with probability ``dropout_probability``; an image
    reaches the filter ``latency_steps`` steps later. The filter is a Kalman filter per
    coordinate with a random-walk model (process noise ``process_std`` per step), started
    from an image taken at reset (before the first command; no latency, no dropout).
    """

    noise_std: float = 0.05
    """σ: measurement noise per coordinate [a] (0 to 10)."""
    latency_steps: int = 1
    """L: steps between imaging and the estimate (0 to 32)."""
    dropout_probability: float = 0.05
    """Probability that an image is lost [-] (0 to < 1)."""
    process_std: float = 0.3
    """Random-walk standard deviation of a sphere per step [a] (> 0 to 100)."""
    bond_tolerance: float = 0.1
    """Relative bond tolerance of the clusters seen in the estimates (d ≤ (a_i + a_j)(1 + tol)) [-] (0 to 1)."""

    def __post_init__(self):
        checks = (("noise_std", 0.0, 10.0, True), ("latency_steps", 0, 32, True),
                  ("dropout_probability", 0.0, 1.0, False), ("process_std", 0.0, 100.0, None),
                  ("bond_tolerance", 0.0, 1.0, True))
        for name, lo, hi, closed_lo in checks:
            v = getattr(self, name)
            if name == "latency_steps" and (not isinstance(v, (int, np.integer)) or isinstance(v, bool)):
                raise ConfigError(f"tracking.latency_steps = {v!r}: allowed an integer in [0, 32]")
            ok = math.isfinite(v) and v <= hi and (v >= lo if closed_lo else v > lo)
            if name == "dropout_probability":
                ok = math.isfinite(v) and 0.0 <= v < 1.0
            if not ok:
                rng = "[0, 1)" if name == "dropout_probability" else (f"[{lo}, {hi}]" if closed_lo else f"({lo}, {hi}]")
                raise ConfigError(f"tracking.{name} = {v!r}: allowed range {rng}")

    @classmethod
    def coerce(cls, value) -> "AggregateTracking":
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            unknown = set(value) - set(cls.__dataclass_fields__)
            if unknown:
                raise ConfigError(f"tracking: unknown key {sorted(unknown)[0]!r} (allowed "
                                  f"{', '.join(cls.__dataclass_fields__)})")
            return cls(**value)
        raise ConfigError(f"tracking = {value!r}: allowed None, a dict or AggregateTracking")

    def as_dict(self) -> dict:
        return asdict(self)


class Tracker:
    """The imaging and filter of :class:`AggregateTracking` for N spheres in ``dim`` dimensions.

    ``reset(true [N, ≥dim] m, rng)`` takes the first image (the estimate starts there, with
    variance σ²); ``step(true)`` images the true positions and returns the estimate
    [N, dim] m. Random numbers come from ``rng`` (the environment's measurement generator).
    """

    def __init__(self, cfg: AggregateTracking, n: int, dim: int, radius: float):
        self.cfg = cfg
        self.n, self.dim = int(n), int(dim)
        self.sigma = cfg.noise_std * radius
        self.q = (cfg.process_std * radius) ** 2
        self.r = self.sigma ** 2

    #: steps of imaging noise drawn at once (the draws depend on the seed only)
    BLOCK = 64

    def reset(self, true, rng: np.random.Generator) -> np.ndarray:
        self.rng = rng
        x = np.asarray(true, dtype=np.float64)[:, :self.dim]
        self.est = x + self.sigma * rng.standard_normal((self.n, self.dim))
        self.p = self.r
        lag = self.cfg.latency_steps
        self._ring = np.zeros((lag + 1, self.n, self.dim))
        self._have = np.zeros(lag + 1, dtype=bool)
        self._k = 0                      # images taken
        self._i = self.BLOCK             # position in the drawn block
        return self.est

    def _draw(self):
        self._nu = self.rng.standard_normal((self.BLOCK, self.n, self.dim))
        self._lost = self.rng.random(self.BLOCK) < self.cfg.dropout_probability
        self._i = 0

    def step(self, true) -> np.ndarray:
        if self._i >= self.BLOCK:
            self._draw()
        x = np.asarray(true)[:, :self.dim]
        slot = self._k % self._ring.shape[0]
        have = not self._lost[self._i]
        if have:
            np.multiply(self._nu[self._i], self.sigma, out=self._ring[slot])
            self._ring[slot] += x
        self._have[slot] = have
        self._i += 1
        self._k += 1
        lag = self.cfg.latency_steps
        self.p += self.q                                   # predict: random walk
        if self._k > lag:                                  # the image of L steps ago arrives
            old = (self._k - 1 - lag) % self._ring.shape[0]
            if self._have[old]:                            # update
                k = self.p / (self.p + self.r) if self.p + self.r > 0 else 1.0
                self.est += k * (self._ring[old] - self.est)
                self.p = (1.0 - k) * self.p
        return self.est


# ---------------------------------------------------------------------------------------
# Step guard for commanded fields
# ---------------------------------------------------------------------------------------


class FieldGuard:
    """Pass commanded fields through :func:`mrinav.dem.guard.check_step`.

    The guard's rules depend on a command only through the gradient's norm ``‖G‖`` (its
    force scale takes the saturation moment, whatever the field's magnitude;
    ``mrinav.dem.guard.scales``), and every rule's step falls as ``‖G‖`` grows (tested). At
    construction the plan's step is checked at the largest norm the action space can command,
    ``√2 |g|_max`` (``‖G‖² = 1.5 (u·g)² + 2 |g − (u·g)u|²``); if it holds there, no command
    needs a check. Otherwise every command above the largest norm checked stable at the plan's
    step is checked. :meth:`substeps` returns the sub-steps ``k`` of ``dt/k`` a command needs
    (the smallest stable one; 1: none), a pure function of the command, or raises
    :class:`mrinav.dem.guard.StepRefused` with the guard's message: with ``policy="refuse"``
    for any command the plan's step does not hold, with ``"adapt"`` beyond ``max_substeps``.
    """

    def __init__(self, particles, physics, method: str, dt: float, max_norm: float, policy: str = "adapt",
                 max_substeps: int = 16):
        if policy not in ("adapt", "refuse"):
            raise ConfigError(f"guard = {policy!r}: allowed 'adapt' or 'refuse'")
        if not 1 <= int(max_substeps) <= 4096:
            raise ConfigError(f"max_substeps = {max_substeps}: allowed range [1, 4096]")
        self.particles, self.physics, self.method = particles, physics, method
        self.dt, self.policy, self.max_substeps = float(dt), policy, int(max_substeps)
        self.checks = 0
        self.stable_norm = 0.0          # largest ‖G‖ checked stable at the plan's step
        g = np.zeros((3, 3))
        g[0, 1] = g[1, 0] = float(max_norm) / math.sqrt(2.0)    # a physical G of that norm
        self.all_stable = self._dt_max(np.asarray(physics.B0, float), g) >= self.dt
        if self.all_stable:
            self.stable_norm = float(max_norm)

    def _dt_max(self, b0, grad) -> float:
        from mrinav.dem.guard import stable_step

        self.checks += 1
        ph = self.physics.replace(B0=np.asarray(b0, float), gradient=np.asarray(grad, float))
        rules = stable_step(self.particles, ph, self.method)
        self._last = ph
        return min(rules.values()) if rules else math.inf

    def substeps(self, b0, grad) -> int:
        from mrinav.dem.guard import StepRefused, check_step

        norm = float(np.linalg.norm(grad))
        if norm <= self.stable_norm:
            return 1
        dt_max = self._dt_max(b0, grad)
        if dt_max >= self.dt:
            self.stable_norm = max(self.stable_norm, norm)
            return 1
        if self.policy == "refuse":
            check_step(self.particles, self._last, self.dt, self.method, policy="refuse")   # raises
        k = int(math.ceil(self.dt / dt_max))
        while self.dt / k > dt_max:
            k += 1
        if k > self.max_substeps:
            try:
                check_step(self.particles, self._last, self.dt, self.method, policy="refuse")
            except StepRefused as err:
                raise StepRefused(f"{err} (more than max_substeps = {self.max_substeps} sub-steps of it)",
                                  err.rule, err.dt, err.dt_max) from None
        return k


__all__ = ["STIMULI", "action_size", "physical_gradient", "field_command", "cluster_stats", "Clusters",
           "AggregateTracking", "Tracker", "FieldGuard"]
