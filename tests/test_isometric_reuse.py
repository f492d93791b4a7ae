"""One basis, many isometric poses (figure 6): a flat sheet rolled into part of a cylinder."""

import numpy as np
import pytest

import eigengrad as eg

NU, NV, LENGTH_V = 48, 32, 2.0


@pytest.fixture(scope="module")
def sheet():
    """A jittered grid on [-pi/2, pi/2] x [0, 2] in the plane z = 0, and its basis."""
    rng = np.random.default_rng(0)
    u, v = np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, NU), np.linspace(0, LENGTH_V, NV), indexing="ij")
    step = np.pi / (NU - 1)
    u = u.ravel() + rng.uniform(-0.2, 0.2, NU * NV) * step
    v = v.ravel() + rng.uniform(-0.2, 0.2, NU * NV) * step
    flat = np.stack([u, v, 0 * u], 1)
    return u, v, flat, eg.SpectralBasis.from_points(flat, n_eigs=60)


def rolled(u, v, radius):
    """The sheet rolled around the y axis (an isometry: arc length u, angle u / radius)."""
    return np.stack([radius * np.sin(u / radius), v, radius - radius * np.cos(u / radius)], 1)


def intrinsic_function(u, v):
    """f = sin(2u) cos(2v) and its gradient on the rolled pose, from the chain rule."""
    return (np.sin(2 * u) * np.cos(2 * v),
            2 * np.cos(2 * u) * np.cos(2 * v), -2 * np.sin(2 * u) * np.sin(2 * v))


def analytic_gradient(u, v, radius):
    _, fu, fv = intrinsic_function(u, v)
    e_u = np.stack([np.cos(u / radius), 0 * u, np.sin(u / radius)], 1)
    e_v = np.tile([0.0, 1.0, 0.0], (u.size, 1))
    return fu[:, None] * e_u + fv[:, None] * e_v


def interior(u, v, margin):
    return (np.abs(u) < np.pi / 2 - margin) & (v > margin) & (v < LENGTH_V - margin)


@pytest.mark.parametrize("radius", [0.8, 0.6])
def test_sheet_basis_on_the_rolled_pose_is_as_good_as_the_pose_basis(sheet, radius):
    u, v, _, sheet_basis = sheet
    pose = rolled(u, v, radius)
    f, _, _ = intrinsic_function(u, v)
    truth = analytic_gradient(u, v, radius)
    pose_basis = eg.SpectralBasis.from_points(pose, n_eigs=60)
    reused = eg.eigen_gradient(sheet_basis, f, points=pose)
    own = eg.eigen_gradient(pose_basis, f)
    inside = interior(u, v, 4 * np.pi / (NU - 1))
    scale = np.linalg.norm(truth, axis=1).max()
    err_reused = np.linalg.norm(reused - truth, axis=1)[inside].mean() / scale
    err_own = np.linalg.norm(own - truth, axis=1)[inside].mean() / scale
    assert err_reused <= 1.1 * err_own, (err_reused, err_own)
    # ... and as good as the same basis on the sheet it was built on: the isometry costs nothing.
    _, fu, fv = intrinsic_function(u, v)
    flat_truth = np.stack([fu, fv, 0 * fu], 1)
    err_flat = np.linalg.norm(eg.eigen_gradient(sheet_basis, f) - flat_truth, axis=1)[inside].mean() / scale
    assert err_reused <= 1.1 * err_flat, (err_reused, err_flat)
    # Tangent to the pose: no component along its normal (the cylinder's radial direction).
    radial = np.stack([np.sin(u / radius), 0 * u, -np.cos(u / radius)], 1)
    assert np.abs(np.einsum("ij,ij->i", reused, radial))[inside].max() < 0.05 * scale


def test_critical_points_survive_the_isometry(sheet):
    u, v, _, sheet_basis = sheet
    f, _, _ = intrinsic_function(u, v)
    flat = eg.critical_points(sheet_basis, f)
    assert flat.count("maximum") >= 1 and flat.count("minimum") >= 1 and flat.count("saddle") >= 1
    for radius in (0.8, 0.6):
        pose = rolled(u, v, radius)
        cp = eg.critical_points(sheet_basis, f, points=pose)
        np.testing.assert_array_equal(np.sort(cp.indices), np.sort(flat.indices))
        np.testing.assert_allclose(cp.positions, pose[cp.indices])


@pytest.mark.parametrize("radius", [0.8, 0.6])
def test_contour_on_several_poses_from_one_basis(sheet, radius):
    """The Jacobi set of x and y is the contour seen along z: where the normal is horizontal,
    the two lines |u| = radius pi / 2."""
    u, v, _, sheet_basis = sheet
    pose = rolled(u, v, radius)
    js = eg.jacobi_set(sheet_basis, pose[:, 0], pose[:, 1], points=pose)
    spacing = np.pi / (NU - 1)
    assert len(js) > 0
    assert np.abs(np.abs(u[js.indices]) - radius * np.pi / 2).max() < 1.5 * spacing
    # Both lines, along their whole length.
    for side in (-1, 1):
        on_side = v[js.indices[np.sign(u[js.indices]) == side]]
        assert on_side.min() < 2 * spacing and on_side.max() > LENGTH_V - 2 * spacing
    long_lines = [line for line in js.polylines if line.size > 10]
    assert len(long_lines) == 2


def test_flat_pose_has_no_contour(sheet):
    u, v, flat, sheet_basis = sheet
    # Seen along z the flat sheet does not fold: kappa keeps one sign.
    js = eg.jacobi_set(sheet_basis, flat[:, 0], flat[:, 1])
    assert len(js) == 0
    assert np.all(js.kappa > 0) or np.all(js.kappa < 0)


def test_pose_of_the_wrong_size_is_refused(sheet):
    u, v, _, sheet_basis = sheet
    f, _, _ = intrinsic_function(u, v)
    pose = rolled(u, v, 0.8)
    with pytest.raises(ValueError, match="shape"):
        eg.eigen_gradient(sheet_basis, f, points=pose[:-1])
    with pytest.raises(ValueError, match="shape"):
        eg.jacobi_set(sheet_basis, pose[:, 0], pose[:, 1], points=pose[:-1])
