"""Free root and fitted bodies: the skeleton's root moves as six virtual joints; BodyShape scales segments."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from helpers import FD_TOL, assert_close, fd_jacobian, urdf

from humim.body import SEGMENTS, BodyShape, apply_body, segment_lengths
from humim.exceptions import ClipError, InvalidParameter, URDFError
from humim.skeleton import DEFAULT_END_EFFECTORS, DEFAULT_URDF, ROOT_JOINTS, Skeleton


def _free(path: Path = DEFAULT_URDF, **kw) -> Skeleton:
    return Skeleton.from_urdf(path, end_effectors=DEFAULT_END_EFFECTORS if path == DEFAULT_URDF else None,
                              root="free", **kw)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    return pin.AngleAxis(angle, np.asarray(axis, float) / np.linalg.norm(axis)).matrix()


def test_free_root_is_a_rigid_motion_of_the_fixed_body(rng: np.random.Generator) -> None:
    """Every frame of the free-root body at (root, q) = T_root applied to the fixed body at q, exactly."""
    fixed, free = Skeleton.default(), _free()
    assert free.joint_names[:6] == list(ROOT_JOINTS) and free.root_joints.tolist() == list(range(6))
    assert free.nq == fixed.nq + 6 and fixed.root_joints.size == 0 and free.root == "free"
    names = [n for n in fixed.frame_names if not n.startswith("universe")]
    for _ in range(5):
        q = fixed.random(rng)
        t = rng.uniform(-1, 1, 3)
        yaw, pitch, roll = rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-0.7, 0.7)
        R = _rot([0, 0, 1], yaw) @ _rot([0, 1, 0], pitch) @ _rot([1, 0, 0], roll)  # yaw, then pitch, then roll
        qf = np.concatenate([t, [yaw, pitch, roll], q])
        expected = fixed.frame_positions(q, names) @ R.T + t
        assert_close(free.frame_positions(qf, names), expected, 1e-12, "free root placement")


@pytest.mark.parametrize("path", [DEFAULT_URDF, urdf("yup_arm.urdf"), urdf("full_body.urdf")], ids=lambda p: p.stem)
def test_free_root_jacobian_matches_finite_differences(path: Path, rng: np.random.Generator) -> None:
    sk = _free(path)
    frame = sk.frame_names[-1]
    for q in sk.random(rng, 2):
        q[sk.root_joints] = rng.uniform(-0.5, 0.5, 6)
        J = sk.jacobian(q, frame)
        assert_close(J[:3], fd_jacobian(lambda x: sk.frame_positions(x, [frame])[0], q), FD_TOL, "linear rows")


def test_free_root_yaw_turns_about_the_body_up_axis() -> None:
    """A y-up URDF turns about y: the head keeps its height under any yaw."""
    sk = _free(urdf("yup_arm.urdf"))
    assert sk.up.tolist() == [0.0, 1.0, 0.0]
    q = sk.rest()
    top = sk.keypoints.get("head", sk.frame_names[-1])
    h0 = sk.frame_positions(q, [top])[0]
    q[sk.joint_index("root_yaw")] = 1.0
    assert sk.frame_positions(q, [top])[0][1] == pytest.approx(h0[1], abs=1e-12)


def test_free_root_keeps_a_world_link_in_place(tmp_path: Path) -> None:
    """An empty 'world' root link joined by a fixed joint: the chain replaces that joint, at its origin."""
    text = urdf("planar_2link.urdf").read_text()
    base = text.split('<link name="')[1].split('"')[0]
    text = text.replace(f'<link name="{base}"', '<link name="world"/>\n  <joint name="world_fixed" type="fixed">'
                        f'<parent link="world"/><child link="{base}"/><origin xyz="0.5 0.2 1.0" rpy="0 0 0.3"/>'
                        f'</joint>\n  <link name="{base}"', 1)
    p = tmp_path / "world.urdf"
    p.write_text(text)
    fixed, free = Skeleton.from_urdf(p), Skeleton.from_urdf(p, root="free")
    q = fixed.rest()
    qf = np.concatenate([np.zeros(6), q])
    assert_close(free.frame_positions(qf, ["tip"]), fixed.frame_positions(q, ["tip"]), 1e-12, "q = 0 is the URDF")
    qf[free.joint_index("root_x")] = 0.25  # translation along the world axis, not the rotated base's
    assert_close(free.frame_positions(qf, ["tip"]), fixed.frame_positions(q, ["tip"]) + [0.25, 0, 0], 1e-12, "x")


def test_free_root_bad_use_is_named(tmp_path: Path) -> None:
    with pytest.raises(InvalidParameter, match="root must be one of"):
        Skeleton.from_urdf(DEFAULT_URDF, root="floating")
    p = tmp_path / "clash.urdf"
    p.write_text(urdf("planar_2link.urdf").read_text().replace('name="elbow"', 'name="root_yaw"'))
    with pytest.raises(URDFError, match=r"clash\.urdf: .*root_yaw"):
        Skeleton.from_urdf(p, root="free")


def test_random_poses_keep_a_free_root_at_rest(rng: np.random.Generator) -> None:
    sk = _free()
    Q = sk.random(rng, 50)
    assert np.all(Q[:, sk.root_joints] == 0.0) and sk.within_limits(Q[0])


# ---------------------------------------------------------------------------------------------- bodies
def test_body_scales_each_segment_by_its_factor() -> None:
    """Every segment's length is its factor x scale x the model's (the segments do not leak into each other)."""
    sk = Skeleton.default()
    base = segment_lengths(sk)
    assert set(base) == {"trunk", "neck", "shoulder_width", "upper_arm", "forearm", "hand"}
    for seg in base:
        got = segment_lengths(apply_body(sk, BodyShape(1.1, {seg: 1.25})))
        for other, v in got.items():
            expect = 1.1 * base[other] * (1.25 if other == seg else 1.0)
            tol = 0.03 if (seg, other) in {("trunk", "shoulder_width"), ("shoulder_width", "shoulder_width")} else 1e-9
            assert v == pytest.approx(expect, rel=tol), (seg, other)


def test_body_upper_arm_and_forearm_are_exact() -> None:
    """Elbow-to-shoulder and wrist-to-elbow distances in any pose follow the factors exactly (rigid chains)."""
    sk = Skeleton.default()
    body = BodyShape(0.9, {"upper_arm": 1.3, "forearm": 0.7}, {"arm": 1.2})
    big = apply_body(sk, body)
    q = sk.rest()
    for side in ("left", "right"):
        pairs = ((f"{side}_shoulder", f"{side}_elbow", 0.9 * 1.3), (f"{side}_elbow", f"{side}_wrist", 0.9 * 0.7))
        for a, b, f in pairs:
            d0 = np.linalg.norm(np.subtract(*sk.frame_positions(q, [a, b])))
            d1 = np.linalg.norm(np.subtract(*big.frame_positions(q, [a, b])))
            assert d1 == pytest.approx(f * d0, rel=1e-12)
    arm0 = next(lb for lb in sk.limbs if lb.name == "left_upper_arm")
    arm1 = next(lb for lb in big.limbs if lb.name == "left_upper_arm")
    assert arm1.radius == pytest.approx(0.9 * 1.2 * arm0.radius)
    assert arm1.length == pytest.approx(0.9 * 1.3 * arm0.length, rel=1e-9)


def test_body_keeps_names_limits_rest_and_composes_from_the_urdf() -> None:
    sk = Skeleton.default()
    a = apply_body(sk, BodyShape(1.2))
    b = apply_body(a, BodyShape(0.8))  # from the URDF's body, not from a
    assert a.joint_names == sk.joint_names and np.array_equal(a.lower, sk.lower) and np.array_equal(a.rest(), sk.rest())
    assert segment_lengths(b)["upper_arm"] == pytest.approx(0.8 * segment_lengths(sk)["upper_arm"])
    assert b.body == BodyShape(0.8)
    q = sk.rest()
    assert_close(a.frame_positions(q, ["pelvis"]), sk.frame_positions(q, ["pelvis"]), 1e-12, "the root stays put")


def test_body_json_round_trip_and_errors(tmp_path: Path) -> None:
    body = BodyShape(1.05, {"upper_arm": 0.95}, {"trunk": 1.2})
    p = body.save(tmp_path / "body.json", Skeleton.default())
    assert BodyShape.load(p) == body
    assert "segment_lengths_m" in p.read_text()
    for bad, match in (({"scale": 3.0}, "outside"), ({"lengths": {"tail": 1.0}}, "unknown segment"),
                       ({"girths": {"arm": "x"}}, "must be a number"), ({"colour": 1}, "unknown field"),
                       ([], "JSON object")):
        with pytest.raises(ClipError, match=match):
            BodyShape.from_json(bad, "body.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ClipError, match=r"bad\.json: invalid JSON"):
        BodyShape.load(tmp_path / "bad.json")
    assert set(SEGMENTS) >= set(body.lengths)


def test_body_on_a_free_root_and_another_urdf() -> None:
    free = _free()
    assert segment_lengths(apply_body(free, BodyShape(1.1)))["trunk"] == pytest.approx(
        1.1 * segment_lengths(free)["trunk"])
    other = Skeleton.from_urdf(urdf("full_body.urdf"))
    q = other.rest()
    big = apply_body(other, BodyShape(1.5))
    h0 = other.frame_positions(q, ["head"])[0] - other.frame_positions(q, ["pelvis"])[0]
    h1 = big.frame_positions(q, ["head"])[0] - big.frame_positions(q, ["pelvis"])[0]
    assert_close(h1, 1.5 * h0, 1e-12, "overall scale on a URDF without the standard segment frames")
    assert math.isclose(big.limbs[0].radius, 1.5 * other.limbs[0].radius)
