from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from motionmanifold.mocap.rotations import (
    bvh_euler_to_matrix,
    euler_to_matrix,
    heading_angle,
    matrix_to_6d,
    matrix_to_bvh_euler,
    matrix_to_quaternion,
    quaternion_to_matrix,
    sixd_to_matrix,
    slerp,
    wrap_angle,
    yaw_matrix,
)

angles = st.lists(st.floats(-3.1, 3.1), min_size=3, max_size=3)
orders = st.sampled_from(["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])


@given(angles, orders)
def test_euler_matches_scipy_extrinsic(a: list[float], order: str) -> None:
    # Acclaim: rotations about fixed axes, first listed first = scipy's extrinsic lowercase order
    expected = Rotation.from_euler(order.lower(), a).as_matrix()
    np.testing.assert_allclose(euler_to_matrix(np.array(a), order), expected, atol=1e-12)


@given(angles, orders)
def test_bvh_euler_round_trip(a: list[float], order: str) -> None:
    m = Rotation.from_euler(order, a).as_matrix()  # intrinsic, channel order
    np.testing.assert_allclose(bvh_euler_to_matrix(np.array(a), order), m, atol=1e-12)
    back = bvh_euler_to_matrix(matrix_to_bvh_euler(m[None], order)[0], order)
    np.testing.assert_allclose(back, m, atol=1e-9)


def test_bvh_euler_is_unwrapped_over_time() -> None:
    # a steady spin through +-180 degrees must give a smooth channel, not a 360-degree jump
    yaw = np.linspace(0, 4 * np.pi, 200)
    m = yaw_matrix(yaw)
    e = matrix_to_bvh_euler(m, "ZYX")
    assert np.max(np.abs(np.diff(e, axis=0))) < 0.1
    np.testing.assert_allclose(bvh_euler_to_matrix(e, "ZYX"), m, atol=1e-9)


@settings(max_examples=50)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_6d_round_trip(q: list[float]) -> None:
    m = Rotation.from_quat(q).as_matrix()
    np.testing.assert_allclose(sixd_to_matrix(matrix_to_6d(m)), m, atol=1e-12)


def test_6d_projects_noise_onto_rotations() -> None:
    rng = np.random.default_rng(0)
    m = sixd_to_matrix(rng.normal(size=(100, 6)))
    np.testing.assert_allclose(m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-12)


def test_heading_and_yaw() -> None:
    theta = np.array([0.0, 0.5, -2.0, 3.0])
    np.testing.assert_allclose(heading_angle(yaw_matrix(theta), np.array([0.0, 0.0, 1.0])), theta, atol=1e-12)
    np.testing.assert_allclose(yaw_matrix(np.array(np.pi / 2)) @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(np.array([3 * np.pi, -3 * np.pi + 0.1])), [-np.pi, -np.pi + 0.1])


def test_slerp_endpoints_and_midpoint() -> None:
    q0 = matrix_to_quaternion(yaw_matrix(np.array([0.0])))
    q1 = matrix_to_quaternion(yaw_matrix(np.array([1.0])))
    for t, angle in [(0.0, 0.0), (0.5, 0.5), (1.0, 1.0)]:
        m = quaternion_to_matrix(slerp(q0, q1, np.array([t])))
        np.testing.assert_allclose(m, yaw_matrix(np.array([angle])), atol=1e-12)
    # the short way round: -q is the same rotation
    m = quaternion_to_matrix(slerp(q0, -q1, np.array([0.5])))
    np.testing.assert_allclose(m, yaw_matrix(np.array([0.5])), atol=1e-12)
