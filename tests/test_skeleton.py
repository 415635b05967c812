"""Skeleton tests: the default model and the test URDFs (y-up, virtual links, meshes, continuous, 35 DoF)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from helpers import FD_TOL, assert_close, fd_jacobian, urdf

from humim.exceptions import InvalidFrame, InvalidJoint, ShapeError, URDFError
from humim.skeleton import DEFAULT_URDF, Skeleton

FK_TOL = 1e-12  # m: the same float64 kinematics computed two ways
ALL_URDFS = [DEFAULT_URDF] + [
    urdf(n)
    for n in (
        "planar_2link.urdf",
        "virtual_links.urdf",
        "yup_arm.urdf",
        "mesh_only.urdf",
        "continuous.urdf",
        "full_body.urdf",
    )
]
LEG_JOINTS = [
    f"{s}_{j}"
    for s in ("left", "right")
    for j in ("hip_flex", "hip_abd", "hip_rot", "knee", "ankle", "subtalar")
]


def _body_frames(sk: Skeleton, k: int = 4) -> list[str]:
    """Up to k body frames spread along the model (the deepest ones included)."""
    names = [f.name for f in sk.model.frames if f.type == pin.FrameType.BODY and f.name != "universe"]
    idx = np.unique(np.linspace(0, len(names) - 1, min(k, len(names))).round().astype(int))
    return [names[i] for i in idx]


@pytest.mark.parametrize("path", ALL_URDFS, ids=lambda p: p.stem)
def test_jacobian_matches_finite_differences(path, rng):
    """6 x nq LOCAL_WORLD_ALIGNED Jacobian vs central differences of position and world rotation."""
    sk = Skeleton.from_urdf(path)
    for q in sk.random(rng, 3):
        for name in _body_frames(sk):
            J = sk.jacobian(q, name)
            assert J.shape == (6, sk.nq)
            J_pos = fd_jacobian(lambda x, name=name: sk.frame_positions(x, [name])[0], q)
            R0 = sk.frame_placement(q, name)[:3, :3]

            def rot(x, name=name, R0=R0):
                return pin.log3(sk.frame_placement(x, name)[:3, :3] @ R0.T)  # world-axes rotation vector

            J_rot = fd_jacobian(rot, q)
            assert_close(J[:3], J_pos, FD_TOL, f"{path.stem}:{name} linear rows")
            assert_close(J[3:], J_rot, FD_TOL, f"{path.stem}:{name} angular rows")


@pytest.mark.parametrize("path", [DEFAULT_URDF, urdf("continuous.urdf")], ids=lambda p: p.stem)
def test_kinematics_agrees_with_single_frame_calls(path, rng):
    sk = Skeleton.from_urdf(path)
    names = _body_frames(sk, 3)
    fids = sk.frame_ids(names)
    q = sk.random(rng)
    M, Js = sk.kinematics(q, fids)
    for name, Mi, Ji in zip(names, M, Js, strict=True):
        assert_close(Mi.homogeneous, sk.frame_placement(q, name), FK_TOL, name)
        assert_close(Ji, sk.jacobian(q, name), FK_TOL, name)


def test_default_model_shape(upper_body):
    assert upper_body.nq == 24
    assert len(upper_body.joint_names) == 24
    assert np.all(upper_body.lower < upper_body.upper)
    assert upper_body.within_limits(upper_body.rest())
    assert set(upper_body.end_effectors) == {"head", "left_hand", "right_hand"}
    # the head is above the pelvis at rest (z up)
    assert upper_body.frame_positions(upper_body.rest(), ["head"])[0, 2] > 0.5


def test_y_up_convention():
    sk = Skeleton.from_urdf(urdf("yup_arm.urdf"))
    assert_close(sk.up, [0.0, 1.0, 0.0], 0.0, "up axis")
    P = sk.frame_positions(np.zeros(sk.nq), ["pelvis", "head", "left_hand"])
    assert P[1, 1] - P[0, 1] == pytest.approx(0.2 + 0.42 + 0.15, abs=FK_TOL)  # head straight above along +y
    assert P[2, 1] < P[1, 1]  # hands hang below the head


def test_zero_length_virtual_links(rng):
    sk = Skeleton.from_urdf(urdf("virtual_links.urdf"))
    assert sk.joint_names == ["sh_flex", "sh_abd", "sh_rot", "elbow"]
    for q in sk.random(rng, 5):
        P = sk.frame_positions(q, ["sh_v1", "sh_v2", "upper_arm"])
        assert_close(P[0], P[1], FK_TOL, "virtual links coincide")
        assert_close(P[1], P[2], FK_TOL, "virtual links coincide")
        # forearm length is preserved whatever the shoulder does
        H = sk.frame_positions(q, ["forearm", "hand"])
        assert np.linalg.norm(H[1] - H[0]) == pytest.approx(0.25, abs=FK_TOL)
    assert all(lb.radius > 0 for lb in sk.limbs)
    assert {lb.frame for lb in sk.limbs} == {"torso", "upper_arm", "forearm"}  # no limb on the virtual links


def test_mesh_only_limbs_from_bounding_boxes():
    sk = Skeleton.from_urdf(urdf("mesh_only.urdf"))
    assert len(sk.limbs) == 3
    for lb in sk.limbs:
        assert lb.shape == "mesh"
        assert_close(lb.size, [0.1, 0.1, 0.4], 1e-9, f"{lb.name} bounding box")
        # capsule along the longest (z) edge, radius = mean half-width of the short edges
        assert lb.radius == pytest.approx(0.05)
        assert_close(lb.start, [0, 0, 0.2 - 0.15], 1e-9, lb.name)
        assert_close(lb.end, [0, 0, 0.2 + 0.15], 1e-9, lb.name)


def test_continuous_joints_keep_one_angle_each(rng):
    sk = Skeleton.from_urdf(urdf("continuous.urdf"))
    assert sk.nq == 4 and sk.model.nq == 6 and sk.model.nv == 4
    cont = [sk.joint_index("yaw"), sk.joint_index("roll")]
    assert np.all(np.isinf(sk.lower[cont])) and np.all(np.isinf(sk.upper[cont]))
    q = sk.random(rng)
    assert np.all(np.abs(q[cont]) <= math.pi)
    qp = sk.to_pinocchio(q)
    assert qp.shape == (6,)
    assert_close(sk.from_pinocchio(qp), q, 1e-12, "round trip")
    # a full turn of a continuous joint is the same pose
    q2 = q.copy()
    q2[cont[0]] += 2 * math.pi
    assert_close(sk.frame_positions(q2, ["tip"]), sk.frame_positions(q, ["tip"]), 1e-12, "2 pi periodic")
    with pytest.raises(ShapeError):
        sk.frame_positions(qp, ["tip"])  # a Pinocchio configuration is not humim's q


def test_full_body_with_locked_legs(rng):
    full = Skeleton.from_urdf(urdf("full_body.urdf"))
    assert full.nq == 35
    values = {n: 0.1 * (i % 3) for i, n in enumerate(LEG_JOINTS)}  # some legs joints away from neutral
    sk = Skeleton.from_urdf(urdf("full_body.urdf"), locked_joints=values)
    assert sk.nq == 23
    assert not set(LEG_JOINTS) & set(sk.joint_names)
    assert sk.locked_joints == pytest.approx(values)
    frames = ["head", "left_hand", "right_hand", "left_foot", "right_foot"]
    for q in sk.random(rng, 3):
        # reference: the full model with the leg joints at their locked values
        q_full = full.q_from_dict({**sk.q_to_dict(q), **values}, base=np.zeros(full.nq))
        assert_close(sk.frame_positions(q, frames), full.frame_positions(q_full, frames), 1e-12, "locked FK")
    with pytest.raises(InvalidJoint, match="valid joints: .*left_knee"):
        Skeleton.from_urdf(urdf("full_body.urdf"), locked_joints=["left_kne"])


def test_unknown_frame_lists_valid_names(upper_body):
    with pytest.raises(InvalidFrame, match=r"unknown frame 'left_hnd'; valid frames: .*left_hand") as info:
        upper_body.frame_positions(upper_body.rest(), ["left_hnd"])
    assert "head" in info.value.valid


def test_random_within_limits(upper_body, rng):
    Q = upper_body.random(rng, 200)
    assert Q.shape == (200, upper_body.nq)
    assert all(upper_body.within_limits(q) for q in Q)
    # and it spans the box (not a degenerate sampler)
    assert np.all(Q.min(0) < upper_body.lower + 0.2 * (upper_body.upper - upper_body.lower))


def test_q_from_dict_names_a_bad_value(upper_body: Skeleton) -> None:
    """A joint value that is not a number, or not finite, is refused naming the joint."""
    from humim.exceptions import InvalidParameter

    for bad in ("abc", None, [1.0, 2.0], float("nan")):
        with pytest.raises(InvalidParameter, match="left_elbow_flexion"):
            upper_body.q_from_dict({"left_elbow_flexion": bad})
    with pytest.raises(InvalidJoint):
        upper_body.q_from_dict({"no_such_joint": 0.1})


def _edited_planar(tmp_path: Path, name: str, edit: Callable[[str], str]) -> Path:
    text = urdf("planar_2link.urdf").read_text()
    out = tmp_path / f"{name}.urdf"
    out.write_text(edit(text))
    assert out.read_text() != text
    return out


def test_urdf_details_pinocchio_accepts_are_reported(tmp_path: Path) -> None:
    """What the URDF means but humim does differently is warned, naming the file and the joints or links."""
    from humim.exceptions import HumimWarning

    mimic = _edited_planar(tmp_path, "mimic", lambda t: t.replace(
        '<axis xyz="0 0 1"/><limit lower="0.0"', '<axis xyz="0 0 1"/><mimic joint="shoulder"/><limit lower="0.0"'))
    with pytest.warns(HumimWarning, match=r"mimic\.urdf: <mimic> joint\(s\) \['elbow'\] are tracked as independent"):
        Skeleton.from_urdf(mimic)
    fixed = _edited_planar(tmp_path, "zero", lambda t: t.replace('lower="0.0" upper="3.0"', 'lower="0" upper="0"'))
    with pytest.warns(HumimWarning, match=r"zero\.urdf: joint\(s\) \['elbow'\] have no <limit> range"):
        sk = Skeleton.from_urdf(fixed)
    assert sk.upper[sk.joint_index("elbow")] == pytest.approx(np.pi)
    mesh = _edited_planar(tmp_path, "mesh", lambda t: t.replace(
        '<collision><origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.03" '
        'length="0.3"/></geometry></collision><visual><origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/>'
        '<geometry><cylinder radius="0.03" length="0.3"/></geometry></visual>',
        '<visual><geometry><mesh filename="package://gone/fore.stl"/></geometry></visual>'))
    with pytest.warns(HumimWarning, match=r"mesh\.urdf: anthropometric capsules substituted for 1 body part.*"
                      r"'fore'.*gone/fore\.stl.*not found.*--package-path.*fore_to_tip"):
        sk = Skeleton.from_urdf(mesh)
    assert [lb.frame for lb in sk.limbs] == ["upper", "fore"]
    sub = sk.limbs[1]  # the forearm's capsule runs from the elbow to the tip, 0.3 m
    assert sub.length == pytest.approx(0.3) and sub.radius == pytest.approx(float(np.clip(0.12 * 0.3, 0.02, 0.07)))


def test_urdf_that_is_not_plain_xml_or_lacks_limits_is_named(tmp_path: Path) -> None:
    xacro = _edited_planar(tmp_path, "xacro", lambda t: t.replace(
        '<robot name="planar_2link">', '<robot name="planar_2link">\n  <xacro:property name="r" value="0.03"/>'))
    with pytest.raises(URDFError, match=r"xacro\.urdf: not valid XML .*expand it first"):
        Skeleton.from_urdf(xacro)
    bare = _edited_planar(tmp_path, "bare", lambda t: t.replace(
        '<limit lower="0.0" upper="3.0" effort="100" velocity="6"/>', ""))
    with pytest.raises(URDFError, match=r"bare\.urdf: not a valid URDF .*joint\(s\) \['elbow'\] have no <limit>"):
        Skeleton.from_urdf(bare)
