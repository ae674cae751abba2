"""Structure analysis on constructed configurations (chains, clusters, agglomerates)."""

import math

import numpy as np
import pytest

from mrinav import analysis as A

a = 1.0


def chain(n, start=(0.0, 0.0), angle_deg=0.0, gap=0.0):
    u = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg)), 0.0])
    return np.array([[start[0], start[1], 0.0]]) + np.arange(n)[:, None] * (2 * a + gap) * u


def test_straight_chain_is_one_linear_chain_along_the_field():
    p = chain(10)
    s = A.chain_statistics(p, a, field_direction=[1, 0, 0])
    assert s["n_clusters"] == 1 and s["n_chains"] == 1 and s["n_free"] == 0
    assert s["fraction_in_chains"] == 1.0 and s["mean_chain_length"] == 10.0
    assert s["length_distribution"] == {"10": 1} and s["fraction_linear"] == 1.0
    assert s["mean_angle_to_field_deg"] == pytest.approx(0.0, abs=1e-9)
    assert s["mean_bow"] == pytest.approx(0.0, abs=1e-12)


def test_two_clusters_and_free_spheres():
    p = np.vstack([chain(5), chain(3, start=(30.0, 0.0)), [[0.0, 20.0, 0.0]], [[50.0, 50.0, 0.0]]])
    lab = A.clusters(p, a)
    assert len(set(lab[:5])) == 1 and len(set(lab[5:8])) == 1 and lab[0] != lab[5]
    assert len(set(lab)) == 4
    s = A.chain_statistics(p, a, [1, 0, 0])
    assert s["n_clusters"] == 4 and s["n_chains"] == 2 and s["n_free"] == 2
    assert s["fraction_in_chains"] == pytest.approx(8 / 10)
    assert s["mean_chain_length"] == pytest.approx(4.0) and s["max_chain_length"] == 5
    assert s["length_distribution"] == {"3": 1, "5": 1}


def test_bond_tolerance():
    p = chain(2, gap=0.08)          # gap 4 % of the contact distance 2a
    assert len(A.bond_pairs(p, a, tol=0.05)) == 1
    assert len(A.bond_pairs(p, a, tol=0.01)) == 0


def test_bond_pairs_match_brute_force_with_polydisperse_radii():
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 40, (1500, 3))
    r = rng.uniform(0.3, 1.2, 1500)
    pairs = A.bond_pairs(p, r, tol=0.1)
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    lim = (r[:, None] + r[None]) * 1.1
    i, j = np.triu_indices(len(p), 1)
    ref = np.column_stack([i, j])[d[i, j] <= lim[i, j]]
    assert len(ref) > 50
    assert np.array_equal(pairs, ref)


def test_labels_do_not_depend_on_order():
    p = np.vstack([chain(4), chain(4, start=(0, 10)), chain(2, start=(20, 0))])
    perm = np.random.default_rng(0).permutation(len(p))
    lab = A.clusters(p, a)
    lab_p = A.clusters(p[perm], a)
    part = {frozenset(np.flatnonzero(lab == k)) for k in set(lab)}
    part_p = {frozenset(perm[np.flatnonzero(lab_p == k)]) for k in set(lab_p)}
    assert part == part_p


@pytest.mark.parametrize("angle", [0.0, 30.0, 60.0, 90.0, 135.0])
def test_angle_to_field(angle):
    s = A.chain_statistics(chain(6, angle_deg=angle), a, [1, 0, 0])
    expected = angle if angle <= 90 else 180 - angle
    assert s["mean_angle_to_field_deg"] == pytest.approx(expected, abs=1e-6)


def test_bow_of_a_bent_chain():
    th = math.radians(20.0)
    p = np.array([[0, 0, 0], [2 * a * math.cos(th), 2 * a * math.sin(th), 0],
                  [4 * a * math.cos(th), 0, 0]])
    rec = A.cluster_summary(p, a, [1, 0, 0])[0]
    assert rec["linear"]
    assert rec["bow"] == pytest.approx(math.sin(th) / (2 * math.cos(th)), rel=1e-9)


def test_branched_and_closed_clusters_are_not_linear():
    tri = np.array([[0, 0, 0], [2, 0, 0], [1, math.sqrt(3), 0]]) * a
    tee = np.array([[0, 0, 0], [2, 0, 0], [4, 0, 0], [2, 2, 0]]) * a
    assert not A.cluster_summary(tri, a)[0]["linear"]
    assert not A.cluster_summary(tee, a)[0]["linear"]
    assert A.cluster_summary(chain(4), a)[0]["linear"]


def test_shear_tilt_signs():
    up = chain(5, start=(0, 10), angle_deg=10.0)
    lo = chain(5, start=(0, -10), angle_deg=-10.0)
    s = A.chain_statistics(np.vstack([up, lo]), a, [1, 0, 0])
    assert s["tilt_upper_deg"] == pytest.approx(10.0, abs=1e-6)
    assert s["tilt_lower_deg"] == pytest.approx(-10.0, abs=1e-6)


def test_single_sphere_properties():
    pr = A.agglomerate_properties([[1.0, 2.0, 3.0]], 2.0, 0.7)
    assert pr.n_particles == 1
    assert pr.radius_of_gyration == pytest.approx(math.sqrt(0.6) * 2.0)
    assert pr.hydrodynamic_radius == pytest.approx(2.0)
    assert pr.volume_equivalent_radius == pytest.approx(2.0)
    assert pr.volume == pytest.approx(4 / 3 * math.pi * 8)
    assert pr.magnetic_volume == pytest.approx(0.7)
    assert pr.center == pytest.approx((1.0, 2.0, 3.0))


def test_chain_properties_against_closed_forms():
    n = 7
    p = chain(n)
    pr = A.agglomerate_properties(p, a, np.full(n, 0.5))
    # Kirkwood-Riseman for a straight chain of touching equal spheres
    s = n / a + sum(1.0 / (2 * a * abs(i - j)) for i in range(n) for j in range(n) if i != j)
    assert pr.hydrodynamic_radius == pytest.approx(n * n / s)
    assert A.hydrodynamic_radius(chain(2), a) == pytest.approx(4 * a / 3)
    # radius of gyration: centres' spread plus the spheres' own 3/5 a²
    x = 2 * a * (np.arange(n) - (n - 1) / 2)
    assert pr.radius_of_gyration == pytest.approx(math.sqrt(np.mean(x**2) + 0.6 * a * a))
    assert pr.length == pytest.approx(2 * a * n)
    assert pr.width == pytest.approx(2 * a)
    assert pr.axis == pytest.approx((1.0, 0.0, 0.0))
    assert pr.magnetic_volume == pytest.approx(3.5)
    assert pr.volume_equivalent_radius == pytest.approx(n ** (1 / 3) * a)
    # the hydrodynamic radius grows more slowly than the length
    assert a < pr.hydrodynamic_radius < pr.length / 2


def test_properties_are_invariant_under_rotation_and_translation():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(12, 3)) * 3
    r = rng.uniform(0.5, 1.0, 12)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    p2 = p @ q.T + np.array([5.0, -2.0, 7.0])
    a1 = A.agglomerate_properties(p, r, r**3)
    a2 = A.agglomerate_properties(p2, r, r**3)
    for k in ("radius_of_gyration", "hydrodynamic_radius", "length", "width", "volume"):
        assert getattr(a1, k) == pytest.approx(getattr(a2, k), rel=1e-9)


def test_compact_cluster_has_smaller_hydrodynamic_radius_than_chain():
    hexa = np.array([[0, 0, 0]] + [[2 * math.cos(t), 2 * math.sin(t), 0]
                                   for t in np.linspace(0, 2 * math.pi, 7)[:-1]])
    assert A.hydrodynamic_radius(hexa, a) < A.hydrodynamic_radius(chain(7), a)


def test_bad_input():
    with pytest.raises(ValueError, match="shape"):
        A.bond_pairs(np.zeros((3, 4)), 1.0)
    with pytest.raises(ValueError, match="radii"):
        A.bond_pairs(np.zeros((3, 3)), -1.0)
    with pytest.raises(ValueError, match="at least one"):
        A.agglomerate_properties(np.zeros((0, 3)), 1.0, 1.0)


def test_agglomerates_largest_first():
    p = np.vstack([chain(3), chain(6, start=(0, 10)), [[40.0, 0.0, 0.0]]])
    ag = A.agglomerates(p, a, 0.5)
    assert [x.n_particles for x in ag] == [6, 3, 1]
    assert ag[0].magnetic_volume == pytest.approx(3.0)
    assert [x.n_particles for x in A.agglomerates(p, a, 0.5, min_size=2)] == [6, 3]
