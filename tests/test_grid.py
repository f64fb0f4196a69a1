"""GridSpec (eqs. 1-2): geometry, conversions and validation."""

import math

import numpy as np
import pytest

from bvm.grid import (
    GridSpec,
    cartesian_cell_count,
    cartesian_to_spherical,
    cell_count_comparison,
    spherical_to_cartesian,
)


def test_paper_grid_shape_and_base():
    spec = GridSpec()
    assert spec.shape == (10, 360, 90)
    assert spec.n_cells == 324_000
    # b = (rho_max / rho_min)^(1/N): unit cells in log-b space (docs/conventions.md section 2).
    assert math.log(spec.rho_max, spec.b) - math.log(spec.rho_min, spec.b) == pytest.approx(10.0)
    assert spec.theta_wraps


def test_edges_match_base():
    spec = GridSpec(n_rho=7, rho_min=0.5, rho_max=4.0)
    e = spec.rho_edges
    assert e[0] == pytest.approx(0.5) and e[-1] == pytest.approx(4.0)
    np.testing.assert_allclose(e[1:] / e[:-1], spec.b)
    np.testing.assert_allclose(np.degrees(spec.theta_edges[[0, -1]]), [-180.0, 180.0])
    np.testing.assert_allclose(np.degrees(spec.phi_edges[[0, -1]]), [-90.0, 90.0])
    assert np.all(np.diff(spec.phi_edges) > 0)


def test_far_corner_index_is_upper_edge():
    spec = GridSpec()
    log_rho, theta_max, phi_max = spec.far_corners
    np.testing.assert_allclose(log_rho, np.log(spec.rho_edges[1:]) / np.log(spec.b))
    np.testing.assert_allclose(log_rho[-1] - log_rho[0], spec.n_rho - 1)
    np.testing.assert_allclose(theta_max, spec.theta_edges[1:])
    np.testing.assert_allclose(phi_max, spec.phi_edges[1:])


def test_cell_volumes_sum_to_shell_volume():
    spec = GridSpec()
    total = spec.cell_volumes().sum()
    assert total == pytest.approx(4.0 / 3.0 * math.pi * (2.5**3 - 1.0**3), rel=1e-9)


def test_cell_of_point_contains_it():
    rng = np.random.default_rng(0)
    spec = GridSpec(n_rho=8, rho_min=0.8, rho_max=5.0, d_theta_deg=2.0, d_phi_deg=3.0)
    # Random points throughout the shell.
    n = 5000
    rho = rng.uniform(0.81, 4.99, n)
    theta = rng.uniform(-math.pi, math.pi, n)
    phi = rng.uniform(-math.pi / 2 + 1e-6, math.pi / 2, n)
    pts = np.stack(spherical_to_cartesian(rho, theta, phi), axis=1)
    idx, inside = spec.points_to_index(pts)
    assert inside.all()
    i, j, k = idx.T
    r, t, p = cartesian_to_spherical(pts)
    assert np.all((spec.rho_edges[i] < r) & (r <= spec.rho_edges[i + 1] * (1 + 1e-12)))
    assert np.all((spec.theta_edges[j] < t + 1e-12) & (t <= spec.theta_edges[j + 1] + 1e-12))
    assert np.all((spec.phi_edges[k] < p + 1e-12) & (p <= spec.phi_edges[k + 1] + 1e-12))


def test_cartesian_spherical_round_trip():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(1000, 3))
    back = np.stack(spherical_to_cartesian(*cartesian_to_spherical(pts)), axis=1)
    np.testing.assert_allclose(back, pts, atol=1e-12)


def test_frame_conventions():
    # X right -> +90 deg azimuth; Y down -> negative elevation; Z forward -> 0.
    r, t, p = cartesian_to_spherical([[1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
    np.testing.assert_allclose(np.degrees(t[[0, 2, 3]]), [90.0, 0.0, 180.0])
    np.testing.assert_allclose(np.degrees(p[1]), 90.0)


def test_index_center_round_trip():
    spec = GridSpec(n_rho=4, d_theta_deg=10.0, d_phi_deg=10.0)
    ii, jj, kk = np.meshgrid(*[np.arange(n) for n in spec.shape], indexing="ij")
    idx = np.stack([ii.ravel(), jj.ravel(), kk.ravel()], axis=1)
    back, inside = spec.spherical_to_index(*spec.index_to_spherical(idx))
    assert inside.all()
    np.testing.assert_array_equal(back, idx)


def test_outside_points_are_reported_not_clamped():
    spec = GridSpec(phi_range_deg=(-30.0, 30.0))
    idx, inside = spec.points_to_index([[0, 0, 0.5], [0, 0, 3.0], [0, -2.0, 0.1], [0, 0, 2.0]])
    assert inside.tolist() == [False, False, False, True]
    assert (idx[~inside] == -1).all()


def test_azimuth_wraps_on_full_circle():
    spec = GridSpec()
    idx, _ = spec.spherical_to_index([1.5, 1.5, 1.5], [math.pi, -math.pi, 3 * math.pi], [0.0, 0.0, 0.0])
    assert idx[:, 1].tolist() == [359, 359, 359]
    idx, _ = spec.spherical_to_index(1.5, -math.pi + 1e-9, 0.0)
    assert idx[0, 1] == 0


def test_partial_azimuth_range_does_not_wrap():
    spec = GridSpec(theta_range_deg=(-60.0, 60.0))
    assert not spec.theta_wraps and spec.n_theta == 120
    _, inside = spec.spherical_to_index(1.5, math.radians(70.0), 0.0)
    assert not inside[0]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"rho_min": 0.0}, "rho_min must be > 0"),
        ({"rho_min": -1.0}, "rho_min must be > 0"),
        ({"rho_max": 1.0}, "must exceed rho_min"),
        ({"n_rho": 0}, "n_rho must be >= 1"),
        ({"d_theta_deg": 7.0}, "does not divide"),
        ({"d_phi_deg": 0.0}, "d_phi_deg must be > 0"),
        ({"phi_range_deg": (-100.0, 90.0)}, "phi_range_deg"),
        ({"theta_range_deg": (10.0, 10.0)}, "theta_range_deg"),
        ({"rho_max": float("nan")}, "finite"),
    ],
)
def test_invalid_specs_raise_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GridSpec(**kwargs)


def test_non_integer_n_rho_rejected():
    with pytest.raises(TypeError):
        GridSpec(n_rho=2.5)


def test_nan_points_rejected():
    with pytest.raises(ValueError, match="NaN"):
        GridSpec().points_to_index([[np.nan, 0, 1]])
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        GridSpec().points_to_index(np.zeros((4, 2)))


def test_dict_round_trip():
    spec = GridSpec(n_rho=12, rho_min=0.8, rho_max=5.0, d_theta_deg=2.0)
    assert GridSpec.from_dict(spec.to_dict()) == spec


def test_paper_cell_count_comparison():
    # Section IV-B: about 1,937,500 cells for 40 mm Cartesian cells, >= 3-fold more than the BVM.
    c = cell_count_comparison()
    assert c["cartesian_bounding_cube"] == 1_937_500
    assert c["reduction"] >= 3.0
    # The tightest Cartesian count (sphere shell volume / cell volume) is still ~3x the BVM.
    shell = cartesian_cell_count(GridSpec())["spherical_shell"]
    assert shell == pytest.approx(4 / 3 * math.pi * (2.5**3 - 1) / 0.04**3, rel=1e-6)
    assert shell / 324_000 > 2.9
