"""Rotations against scipy.spatial.transform.Rotation and closed forms."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from toolkit import rotations as rot

unit = st.floats(-1.0, 1.0, allow_nan=False)
quats = arrays(np.float64, 4, elements=unit).filter(lambda q: np.linalg.norm(q) > 0.1)
angles = arrays(np.float64, 3, elements=st.floats(-3.0, 3.0, allow_nan=False))


def test_skew_vex_cross() -> None:
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, 50, 3))
    assert np.allclose(rot.skew(a) @ b[..., None], np.cross(a, b)[..., None])
    assert np.allclose(rot.vex(rot.skew(a)), a)


def test_quat_dcm_matches_scipy_passive() -> None:
    q = Rotation.random(200, random_state=3).as_quat()
    c = rot.quat_to_dcm(q)
    # scipy's matrix is the active rotation; the passive DCM is its transpose
    assert np.allclose(c, Rotation.from_quat(q).as_matrix().transpose(0, 2, 1), atol=1e-15)
    back = rot.dcm_to_quat(c)
    assert np.allclose(np.abs(np.sum(back * q, axis=1)), 1.0, atol=1e-14)
    assert np.all(back[:, 3] >= 0)


@settings(max_examples=200, derandomize=True)
@given(quats)
def test_dcm_orthonormal_and_quat_unit(q: np.ndarray) -> None:
    c = rot.quat_to_dcm(q)
    assert np.allclose(c @ c.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(c), 1.0)
    qq = rot.dcm_to_quat(c)
    assert np.isclose(np.linalg.norm(qq), 1.0)


def test_euler321_matches_scipy() -> None:
    rng = np.random.default_rng(2)
    e = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(300, 3))
    c = rot.euler321_to_dcm(e)
    # passive 3-2-1 (yaw, pitch, roll) = transpose of scipy's intrinsic 'ZYX'
    ref = Rotation.from_euler("ZYX", e[:, ::-1]).as_matrix().transpose(0, 2, 1)
    assert np.allclose(c, ref, atol=1e-14)
    assert np.allclose(rot.dcm_to_euler321(c), e, atol=1e-12)


def test_chain_inner_letters_cancel() -> None:
    q_bl = Rotation.random(50, random_state=4).as_quat()
    q_li = Rotation.random(50, random_state=5).as_quat()
    q_bi = rot.quat_chain(q_bl, q_li)
    assert np.allclose(rot.quat_to_dcm(q_bi), rot.quat_to_dcm(q_bl) @ rot.quat_to_dcm(q_li))
    # Hamilton product equals scipy's composition
    assert np.allclose(
        np.abs(
            np.sum(
                rot.quat_multiply(q_bl, q_li)
                * (Rotation.from_quat(q_bl) * Rotation.from_quat(q_li)).as_quat(),
                axis=1,
            )
        ),
        1.0,
    )


@settings(max_examples=100, derandomize=True)
@given(angles)
def test_rotation_vector_round_trip(phi: np.ndarray) -> None:
    c = rot.rotation_vector_to_dcm(phi)
    assert np.allclose(c, Rotation.from_rotvec(phi).as_matrix().T, atol=1e-12)
    if np.linalg.norm(phi) < np.pi - 1e-6:
        assert np.allclose(rot.dcm_to_rotation_vector(c), phi, atol=1e-9)


def test_incremental_dcm_second_order() -> None:
    rng = np.random.default_rng(6)
    for scale in (1e-2, 1e-3, 1e-4):
        t = rng.normal(size=(100, 3)) * scale
        err = np.abs(rot.incremental_dcm(t) - rot.rotation_vector_to_dcm(t)).max()
        # eq. 8 is exact to second order: the residual is third order in the angle
        assert err < 0.5 * (np.sqrt(3) * 4 * scale) ** 3


def test_attitude_error_small_angle() -> None:
    c_true = Rotation.random(20, random_state=7).as_matrix()
    e = np.random.default_rng(8).normal(size=(20, 3)) * 1e-4
    c_est = rot.rotation_vector_to_dcm(e) @ c_true
    assert np.allclose(rot.attitude_error_B(c_est, c_true), e, atol=1e-15)


def test_lvlh_circular_orbit() -> None:
    r = np.array([7e6, 0.0, 0.0])
    v = np.array([0.0, 7.5e3, 0.0])
    c = rot.lvlh_dcm(r, v)
    assert np.allclose(c @ (-r / np.linalg.norm(r)), [0, 0, 1])  # -r_hat is +z_L (nadir)
    assert np.allclose(c @ v / np.linalg.norm(v), [1, 0, 0])  # velocity along +x_L
    assert np.allclose(c @ np.array([0, 0, 1.0]), [0, -1, 0])  # orbit normal is -y_L
    assert np.allclose(c @ c.T, np.eye(3))


def test_compiled_kernels_match_the_vectorized_api_and_scipy() -> None:
    """The compiled dcm9 kernels (simulator, estimators) against the numpy API and scipy."""
    R = rot
    rng = np.random.default_rng(3)
    rots = Rotation.random(200, random_state=rng)
    # 180 deg turns about each axis and their neighbours exercise every Shepperd branch
    extra = Rotation.from_rotvec(np.vstack([np.eye(3) * np.pi, np.eye(3) * (np.pi - 1e-3)]))
    for r in list(rots) + list(extra):
        c = r.as_matrix().T  # passive C_BI of the active rotation (toolkit contract)
        c9 = tuple(c.ravel())
        q = np.array(R.dcm9_to_quat(c9))
        np.testing.assert_allclose(q, R.dcm_to_quat(c), atol=1e-14)
        qs = r.as_quat()  # scipy: the same quaternion up to sign
        np.testing.assert_allclose(q, qs * np.sign(qs[3] if qs[3] != 0 else 1.0), atol=1e-14)
        np.testing.assert_allclose(np.array(R.quat_to_dcm9(*q)).reshape(3, 3), c, atol=1e-14)
        eul = R.dcm_to_euler321(c)
        np.testing.assert_allclose(np.array(R.dcm9_to_euler321(c9)), eul, atol=1e-13)
        np.testing.assert_allclose(
            np.array(R.euler321_to_dcm9(*eul)).reshape(3, 3), R.euler321_to_dcm(eul), atol=1e-14
        )
        m = rng.normal(size=(3, 3))
        m9 = tuple(m.ravel())
        np.testing.assert_allclose(np.array(R.mul9(c9, m9)).reshape(3, 3), c @ m, atol=1e-14)
        np.testing.assert_allclose(np.array(R.mul9_nt(c9, m9)).reshape(3, 3), c @ m.T, atol=1e-14)
        np.testing.assert_allclose(np.array(R.mul9_tn(c9, m9)).reshape(3, 3), c.T @ m, atol=1e-14)
    for t in rng.normal(scale=1e-2, size=(50, 3)):
        np.testing.assert_allclose(
            np.array(R.incremental_dcm9(*t)).reshape(3, 3), R.incremental_dcm(t), atol=1e-16
        )
        np.testing.assert_allclose(
            np.array(R.small_rotation9(*t, tuple(np.eye(3).ravel()))).reshape(3, 3),
            np.eye(3) - R.skew(t),
            atol=1e-17,
        )
    for t in np.vstack([rng.normal(scale=1.0, size=(20, 3)), [[1e-7, 0, 0], [0, 0, 0]]]):
        np.testing.assert_allclose(
            np.array(R.rotvec_to_dcm9(*t)).reshape(3, 3), R.rotation_vector_to_dcm(t), atol=1e-15
        )
        # scipy's active rotation of the vector t, transposed: the passive exp(-[t x])
        np.testing.assert_allclose(
            np.array(R.rotvec_to_dcm9(*t)).reshape(3, 3),
            Rotation.from_rotvec(t).as_matrix().T,
            atol=1e-15,
        )
    # one cheap re-orthonormalisation step squares a small orthogonality error
    c = rots[0].as_matrix() + rng.normal(scale=1e-6, size=(3, 3))
    cc = np.array(R.orthonormalize9(tuple(c.ravel()))).reshape(3, 3)
    assert np.abs(cc @ cc.T - np.eye(3)).max() < 1e-11  # from ~1e-6
    np.testing.assert_allclose(cc, R.orthonormalize(c), atol=1e-11)
    # the residual of eq. 25: E = I - [r x] for a small rotation r
    r = np.array([1e-4, -2e-4, 3e-4])
    e9 = R.rotvec_to_dcm9(*r)
    np.testing.assert_allclose(np.array(R.residual9(e9)), r, rtol=1e-7)
