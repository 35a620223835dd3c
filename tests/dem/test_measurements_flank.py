"""The flank fits of the heap test on synthetic heaps of grains of known slope.

A synthetic heap is a packing of grains cut by the heap's surface: a face-centred cubic crystal of grains of
diameter 0.1 m ± 5 % (the production grains; neighbours 1.05 D apart so that none overlap), turned to a random
orientation and offset, keeps every grain wholly under the surface (top at or below it) and above the plate,
over a plate 20 D wide and 12 D thick as in the heap test. Its surface grains then sit up to about one layer
below the surface, at random: the roughness of a real heap, to within a factor. Tolerances, from 40 such heaps
per case (measured before the tolerances were set): the mean error stayed within 0.2° (no bias), one heap's
error scattered by 0.4-1.0° (standard deviation) and never passed 3° (the largest, 2.95°, a 25° flank of an
asymmetric ridge). Tested on 12 heaps per case: their mean within 0.75° (2.5 standard errors of a 12-heap
mean at 1° of scatter) and every heap within 3°.

* :func:`dem.measurements.angle_of_repose` (the article's ten segments on one flank) on wedges of 20-45°,
  and with 30 % of the grains removed at random (a looser, rougher surface);
* :func:`dem.measurements.ridge_repose_angles` (both flanks and the crest fitted at once) on symmetric and
  asymmetric ridges whose crest lies off the plate's centre, where splitting the plate at its centre
  (:func:`dem.scenes.heap.heap_repose_angle`'s ten-segment angle) misreads the steeper flank.
"""
import math

import numpy as np
import pytest

from dem.measurements import angle_of_repose, ridge_repose_angles
from dem.scenes.heap import heap_repose_angle

D = 0.1
L = 10 * D       # one flank: half the plate of the heap test
T = 12 * D       # the container's thickness
MEAN_TOL = 0.75  # deg, mean error over the heaps of a case
ONE_TOL = 3.0    # deg, any one heap
N_HEAPS = 12


def _fcc(extent, a, rng):
    """FCC crystal of cube edge a [m] covering a ball of radius `extent` [m], randomly turned and offset."""
    n = int(extent / a) + 2
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    cells = np.stack(np.meshgrid(*[np.arange(-n, n)] * 3, indexing="ij"), -1).reshape(-1, 1, 3)
    p = (cells + basis).reshape(-1, 3) * a
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return p @ rot.T + rng.uniform(0.0, a, 3)


def _packed_heap(surface, x_range, seed, dispersion=0.05, vacancies=0.0):
    """Grains of a random FCC packing under ``surface(x)`` [m] and above the plate, x in x_range."""
    rng = np.random.default_rng(seed)
    a = math.sqrt(2.0) * D * (1.0 + dispersion)  # nearest neighbours D (1 + dispersion) apart
    p = _fcc(max(abs(x_range[0]), abs(x_range[1]), T, surface(np.array([0.0]))[0]) + a, a, rng)
    r = 0.5 * D * (1.0 + rng.uniform(-dispersion, dispersion, len(p)))
    keep = ((p[:, 0] >= x_range[0]) & (p[:, 0] <= x_range[1]) & (np.abs(p[:, 1]) <= T / 2)
            & (p[:, 2] - r >= 0.0) & (p[:, 2] + r <= surface(p[:, 0])))
    if vacancies:
        keep &= rng.uniform(size=len(p)) >= vacancies
    return p[keep], r[keep]


def _wedge(phi, seed, **kw):
    t = math.tan(math.radians(phi))
    return _packed_heap(lambda x: t * (L - x), (0.0, L), seed, **kw)


def _ridge(phi_left, phi_right, seed):
    """A ridge over the plate |x| <= L whose flanks reach its edges: the crest is where the flanks meet."""
    tl, tr = math.tan(math.radians(phi_left)), math.tan(math.radians(phi_right))
    return _packed_heap(lambda x: np.minimum(tl * (L + x), tr * (L - x)), (-L, L), seed)


def _check(errors):
    errors = np.asarray(errors)
    assert abs(errors.mean()) <= MEAN_TOL, errors
    assert np.abs(errors).max() <= ONE_TOL, errors


@pytest.mark.parametrize("phi", [20.0, 30.0, 40.0, 45.0])
def test_ten_segments_recover_the_slope_of_a_packed_wedge(phi):
    errors = []
    for seed in range(N_HEAPS):
        p, r = _wedge(phi, seed)
        out = angle_of_repose(p[:, 0], p[:, 2], r)
        assert out["slope"] < 0.0  # falls away from the crest at x = 0
        errors.append(out["phi_deg"] - phi)
    _check(errors)


@pytest.mark.parametrize("phi", [25.0, 40.0])
def test_ten_segments_on_a_loose_rough_wedge(phi):
    # 30 % of the grains missing at random: the highest grain of a segment is often one layer lower, which
    # shifts the points down together and scatters them, but does not tilt the line
    errors = []
    for seed in range(N_HEAPS):
        p, r = _wedge(phi, seed, vacancies=0.3)
        errors.append(angle_of_repose(p[:, 0], p[:, 2], r)["phi_deg"] - phi)
    _check(errors)


@pytest.mark.parametrize("phi_left, phi_right", [(30.0, 30.0), (25.0, 35.0), (20.0, 40.0), (40.0, 30.0)])
def test_ridge_fit_recovers_both_flanks_and_the_crest(phi_left, phi_right):
    tl, tr = math.tan(math.radians(phi_left)), math.tan(math.radians(phi_right))
    crest = L * (tr - tl) / (tl + tr)  # where tl (L + x) = tr (L - x)
    left, right, mean, crests = [], [], [], []
    for seed in range(N_HEAPS):
        p, r = _ridge(phi_left, phi_right, seed)
        out = ridge_repose_angles(p[:, 0], p[:, 2], r, lo=-L, hi=L)
        left.append(out["phi_left_deg"] - phi_left)
        right.append(out["phi_right_deg"] - phi_right)
        mean.append(out["phi_deg"] - 0.5 * (phi_left + phi_right))
        crests.append(out["crest_x"] - crest)
        # the outermost segments may be empty: a grain needs 1 D of height under the surface
        k = out["points"].shape[0]
        assert 14 <= k <= 20 and out["n_left_points"] + out["n_right_points"] == k
    _check(left)
    _check(right)
    _check(mean)
    assert np.abs(crests).max() <= 1.5 * D  # the crest within a segment and a half


def test_heap_repose_angle_reports_the_ridge_fit_and_the_split_at_the_centre_misreads_an_offset_crest():
    # flanks of 25 and 35 deg meet 2 D right of the centre: the right half of the plate holds 2 D of the
    # left flank, which flattens the ten-segment angle of the right flank by about 6 deg (about 3 deg on
    # the mean); the ridge fit is unbiased
    split, ridge = [], []
    for seed in range(N_HEAPS):
        p, r = _ridge(25.0, 35.0, seed)
        out = heap_repose_angle(p, r, half_width=L)
        split.append(out["phi_right_deg"] - 35.0)
        ridge.append(out["phi_ridge_right_deg"] - 35.0)
        assert out["phi_ridge_deg"] == pytest.approx(0.5 * (out["phi_ridge_left_deg"] + out["phi_ridge_right_deg"]))
        assert out["ridge"]["crest_x"] == pytest.approx(L * 0.1987, abs=1.5 * D)
    assert np.mean(split) < -4.0
    _check(ridge)


def test_ridge_fit_on_exact_tent_points():
    # one grain per segment exactly on a tent of slopes 0.5 and 1.0, crest at x = 0.2: recovered to rounding
    x = np.linspace(-0.975, 0.975, 20)
    z = np.minimum(0.6 + 0.5 * (x - 0.2), 0.6 - 1.0 * (x - 0.2))
    out = ridge_repose_angles(x, z, np.full(20, 0.01), lo=-1.0, hi=1.0, n_crest=4001)
    assert out["slope_left"] == pytest.approx(0.5, abs=1e-3) and out["slope_right"] == pytest.approx(1.0, abs=1e-3)
    assert out["crest_x"] == pytest.approx(0.2, abs=1e-3) and out["crest_height"] == pytest.approx(0.6, abs=1e-3)
    assert out["phi_left_deg"] == pytest.approx(math.degrees(math.atan(0.5)), abs=0.05)


@pytest.mark.parametrize("args, kwargs, match", [
    (([0.0, 0.1, 0.2, 0.3], [0.0, 1.0, 1.0, 0.0], [0.01] * 4), {"n_segments": 3}, "n_segments"),
    (([0.0, 0.1, 0.2], [0.0, 1.0, 0.0], [0.01] * 3), {}, "four particles"),
    (([0.0, 0.1, 0.2, 0.3], [0.0, 1.0, 1.0, 0.0], [0.01] * 4), {"lo": 1.0, "hi": 0.0}, "hi must"),
    (([0.0, 0.1, 0.2, 0.3], [0.0, 1.0, np.nan, 0.0], [0.01] * 4), {}, "height"),
    (([0.0, 0.0, 0.0, 1.0], [0.0, 1.0, 1.0, 0.0], [0.01] * 4), {"n_segments": 10}, "segments hold"),
])
def test_ridge_fit_rejects_bad_inputs(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ridge_repose_angles(*args, **kwargs)
