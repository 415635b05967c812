"""People who are not the model: the bundled full body, bodies (BodyShape) rendered as they are, clothes,
drawing styles, presets and random people, and the CLI that makes their clips."""

from __future__ import annotations

import importlib.util
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from helpers import REPO

from humim.body import GIRTHS, SEGMENTS, BodyShape, apply_body, segment_lengths
from humim.camera import Camera
from humim.exceptions import InvalidParameter
from humim.io import load_clip, load_truth
from humim.skeleton import DEFAULT_URDF, STANDARD_KEYPOINTS, Skeleton
from humim.synth import (
    DEFAULT_MATERIALS,
    FULL_BODY_URDF,
    PRESETS,
    Appearance,
    Outfit,
    Renderer,
    SynthSettings,
    default_camera,
    make_clip,
    random_person,
)
from humim.synth.people import GIRTH_RANGE, HEIGHT_RANGE, LENGTH_RANGE, SKIN_TONES
from humim.synth.render import primitives_from_skeleton

H = 1.75  # height of the bundled models [m]
LEGS = ("left_hip", "left_knee", "left_ankle", "left_foot", "right_hip", "right_knee", "right_ankle", "right_foot")
TINY = dict(fps=10.0, width=160, height=120, video="png", noise_sigma=0.0, illumination_drift=0.0)


@pytest.fixture(scope="module")
def full_body() -> Skeleton:
    return Skeleton.from_urdf(FULL_BODY_URDF)


# ---------------------------------------------------------------------------------------------- the full body
def test_full_body_upper_body_is_upper_body_urdf(upper_body: Skeleton, full_body: Skeleton) -> None:
    """Same joints (names, axes, limits, origins) and the same frames at q = 0, within 1e-9."""
    q_u, q_f = np.zeros(upper_body.nq), np.zeros(full_body.nq)
    for name in upper_body.frame_names:
        T_u = upper_body.frame_placement(q_u, name)
        T_f = full_body.frame_placement(q_f, name)
        np.testing.assert_allclose(T_f, T_u, rtol=0, atol=1e-9, err_msg=name)
    joints = {j.get("name"): j for j in ET.parse(FULL_BODY_URDF).getroot().iter("joint")}
    for j in ET.parse(DEFAULT_URDF).getroot().iter("joint"):
        other = joints[j.get("name")]
        j.tail = other.tail = None  # the whitespace after the element
        assert ET.tostring(other) == ET.tostring(j), j.get("name")
    i = [full_body.joint_index(n) for n in upper_body.joint_names]
    np.testing.assert_array_equal(full_body.lower[i], upper_body.lower)
    np.testing.assert_array_equal(full_body.upper[i], upper_body.upper)


def test_full_body_stands_at_q0_with_winter_proportions(full_body: Skeleton) -> None:
    """Pelvis at the origin, soles at -0.530 H; knee 0.285 H and ankle 0.039 H above the floor, foot 0.152 H
    long (Winter 2009, Fig. 4.1); hip-joint centres 0.36 x 0.24 m from the midline (Bell et al. 1990)."""
    q = np.zeros(full_body.nq)
    kp = dict(zip(full_body.keypoints, full_body.keypoint_positions(q), strict=True))
    floor = -0.530 * H
    np.testing.assert_allclose(kp["pelvis"], 0.0, atol=1e-12)
    for side, s in (("left", 1), ("right", -1)):
        np.testing.assert_allclose(kp[f"{side}_hip"], [0, s * 0.0864, 0], atol=1e-9)
        assert kp[f"{side}_knee"][2] - floor == pytest.approx(0.285 * H, abs=1e-9)
        assert kp[f"{side}_ankle"][2] - floor == pytest.approx(0.039 * H, abs=1e-9)
        foot = next(lb for lb in full_body.limbs if lb.name == f"{side}_foot_link")
        full_body.forward(q)
        M = full_body.data.oMf[full_body.frame_id(foot.frame)]
        c = M.act(foot.T_frame_shape[:3, 3])
        assert c[2] - 0.5 * foot.size[2] == pytest.approx(floor, abs=1e-9)  # the sole on the floor
        assert foot.size[0] == pytest.approx(0.152 * H, abs=1e-4)
        assert floor < kp[f"{side}_foot"][2] < kp[f"{side}_ankle"][2]  # toes: in front, low
        assert kp[f"{side}_foot"][0] > 0.15
    # the leg joints' AAOS ranges [deg]: hip 120/30 flexion, 45/30 abduction, 45/45 rotation; knee 0-135;
    # ankle 20/50 dorsi/plantar; foot 35/15 inversion/eversion
    expect = {"hip_flexion": (-30, 120), "hip_abduction": (-30, 45), "hip_rotation": (-45, 45),
              "knee_flexion": (0, 135), "ankle_flexion": (-50, 20), "ankle_inversion": (-15, 35)}
    for side in ("left", "right"):
        for j, (lo, hi) in expect.items():
            k = full_body.joint_index(f"{side}_{j}")
            assert math.degrees(full_body.lower[k]) == pytest.approx(lo, abs=1e-4)
            assert math.degrees(full_body.upper[k]) == pytest.approx(hi, abs=1e-4)


def test_full_body_joint_directions(full_body: Skeleton) -> None:
    """Positive hip flexion swings the foot forward, knee flexion backward, abduction outward, internal
    rotation turns the toes in, dorsiflexion lifts the toes, inversion turns the sole inward."""
    kp = list(full_body.keypoints)

    def at(**deg: float) -> dict[str, np.ndarray]:
        q = full_body.q_from_dict({k: math.radians(v) for k, v in deg.items()}, np.zeros(full_body.nq))
        return dict(zip(kp, full_body.keypoint_positions(q), strict=True))

    for side, s in (("left", 1), ("right", -1)):
        assert at(**{f"{side}_hip_flexion": 30})[f"{side}_ankle"][0] > 0.3
        assert at(**{f"{side}_knee_flexion": 60})[f"{side}_ankle"][0] < -0.3
        assert s * at(**{f"{side}_hip_abduction": 30})[f"{side}_ankle"][1] > 0.4
        toe = at(**{f"{side}_hip_rotation": 30})[f"{side}_foot"]
        assert s * toe[1] < 0.0864 - 0.05  # toes turned toward the midline
        assert at(**{f"{side}_ankle_flexion": 20})[f"{side}_foot"][2] > at()[f"{side}_foot"][2] + 0.05
    q = full_body.q_from_dict({"left_ankle_inversion": math.radians(30)}, np.zeros(full_body.nq))
    full_body.forward(q)
    R = full_body.data.oMf[full_body.frame_id("left_ankle")].rotation
    assert (R @ [0, 0, -1])[1] < -0.4  # the left sole faces right (medially)


def test_standard_keypoints_include_the_legs(upper_body: Skeleton, full_body: Skeleton) -> None:
    assert set(LEGS) <= set(STANDARD_KEYPOINTS)
    assert set(full_body.keypoints) == set(upper_body.keypoints) | set(LEGS)
    assert not set(LEGS) & set(upper_body.keypoints)
    assert set(segment_lengths(full_body)) == set(SEGMENTS)  # every segment of humim.body, legs included


def test_committed_models_are_what_the_script_writes() -> None:
    spec = importlib.util.spec_from_file_location("make_models", REPO / "scripts" / "make_upper_body_urdf.py")
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    assert mod.build(False) == DEFAULT_URDF.read_text()
    assert mod.build(True) == FULL_BODY_URDF.read_text()


def test_full_body_is_package_data() -> None:
    text = (REPO / "pyproject.toml").read_text()
    assert '"models/*.urdf"' in text and FULL_BODY_URDF.parent.name == "models"


# ---------------------------------------------------------------------------------------------- bodies rendered
def _mask_run(mask: np.ndarray, u: float, v: float, axis: int) -> int:
    """Length of the run of True pixels through (u, v) along image rows (axis 0) or columns (axis 1)."""
    r, c = int(round(v)), int(round(u))
    line = mask[:, c] if axis == 0 else mask[r, :]
    i = r if axis == 0 else c
    assert line[i]
    lo, hi = i, i
    while lo > 0 and line[lo - 1]:
        lo -= 1
    while hi < len(line) - 1 and line[hi + 1]:
        hi += 1
    return hi - lo + 1


@pytest.mark.parametrize("girth", [1.0, 1.3, 0.75])
def test_rendered_forearm_width_is_its_girth(upper_body: Skeleton, girth: float) -> None:
    """Arms abducted 90 deg (forearms horizontal, across the view): the silhouette's height at the forearm's
    middle is the capsule's 2 f r / z, r = 0.04 m x girth x 0.9 (the taper 1 -> 0.8 at mid-length)."""
    sk = apply_body(upper_body, BodyShape(1.0, {}, {"arm": girth}))
    cam = Camera.look_at([2.2, 0, 0.35], [0, 0, 0.35], width=640, height=480, hfov_deg=60)
    q = sk.q_from_dict({"left_shoulder_abduction": math.pi / 2, "right_shoulder_abduction": math.pi / 2},
                       np.zeros(sk.nq))
    _, mask = Renderer(sk, cam, seed=0).render(q)
    elbow, wrist = sk.frame_positions(q, ["left_elbow", "left_wrist"])
    mid = 0.5 * (elbow + wrist)
    u, v = cam.project(mid)
    expected = 2 * cam.K[0, 0] * 0.04 * girth * 0.9 / cam.depth(mid)
    assert _mask_run(mask, u, v, 0) == pytest.approx(expected, abs=1.5)


@pytest.mark.slow
def test_projected_shoulder_width_and_truth_scale_with_the_body(tmp_path: Path, upper_body: Skeleton) -> None:
    """The default camera does not depend on the body: the shoulder width seen in truth.npz scales with
    shoulder_width, and truth keypoints are the rendered (scaled) body's, in world metres."""
    widths = {}
    for k in (1.0, 1.15):
        body = BodyShape(1.0, {"shoulder_width": k})
        clip = make_clip(tmp_path / f"w{k}", SynthSettings(seconds=0.5, motion="rest", body=body, **TINY),
                         progress=False)
        c = load_clip(clip)  # the default model: scene.json names no URDF
        assert "urdf" not in json.loads((clip / "scene.json").read_text())
        assert BodyShape.load(clip / "truth_body.json") == body
        truth = c.truth
        uv = c.camera.project(truth.keypoints[0])
        i, j = truth.keypoint_names.index("left_shoulder"), truth.keypoint_names.index("right_shoulder")
        widths[k] = np.linalg.norm(uv[i] - uv[j])
        scaled = apply_body(c.skeleton(), BodyShape.load(clip / "truth_body.json"))
        np.testing.assert_allclose(truth.keypoints[0], scaled.keypoint_positions(truth.q[0]), atol=1e-12)
        mask = truth.silhouette(0)
        for p in np.rint(uv).astype(int):  # the keypoints of the rendered body lie in its silhouette
            assert mask[p[1], p[0]]
    # the shoulders sit 1.5 cm behind the neck frame: their projection scales with the lateral offset only
    assert widths[1.15] / widths[1.0] == pytest.approx(1.15, rel=0.01)


@pytest.mark.slow
def test_taller_person_is_taller_in_the_image(tmp_path: Path) -> None:
    """Same camera, same pose: the head of a 1.95 m person (scale 1.114) is higher above the pelvis, by the
    ratio of the heights, in truth.npz."""
    out = {}
    for name in ("model", "tall"):
        s = SynthSettings(seconds=0.3, motion="rest", idle=0.0, seed=1, body=PRESETS[name].body, **TINY)
        out[name] = load_truth(make_clip(tmp_path / name, s, progress=False) / "truth.npz")
    h = {n: t.keypoint("head")[0] - t.keypoint("pelvis")[0] for n, t in out.items()}
    np.testing.assert_allclose(h["tall"], h["model"] * 1.95 / 1.75, rtol=1e-9)


# ---------------------------------------------------------------------------------------------- clothes and style
def test_default_appearance_is_the_renderers_default(upper_body: Skeleton) -> None:
    assert Appearance().materials() == DEFAULT_MATERIALS
    assert Appearance().outfit == Outfit()
    a = primitives_from_skeleton(upper_body, np.random.default_rng(3))
    b = primitives_from_skeleton(upper_body, np.random.default_rng(3), Appearance().materials(), outfit=Outfit())
    for p, r in zip(a, b, strict=True):
        assert (p.name, p.z0, p.z1, p.r0, p.r1, p.sag, p.swing) == (r.name, r.z0, r.z1, r.r0, r.r1, r.sag, r.swing)
        np.testing.assert_array_equal(p.scale, r.scale)
        np.testing.assert_array_equal(p.texture, r.texture)


def test_loose_clothes_are_wider_flared_and_do_not_follow_the_limbs(upper_body: Skeleton) -> None:
    cam = default_camera(upper_body, SynthSettings(width=320, height=240))
    q = upper_body.q_from_dict({"left_shoulder_abduction": 1.0, "right_shoulder_abduction": 0.6})
    tight = Renderer(upper_body, cam, seed=0)
    loose = Renderer(upper_body, cam, seed=0, outfit=Outfit("loose", 0.3))
    m_tight = tight.render(q, 0.0)[1]
    m0, m1 = loose.render(q, 0.0)[1], loose.render(q, 0.7)[1]
    assert m0.sum() > 1.15 * m_tight.sum()  # wider
    assert (m_tight & ~m0).sum() < 0.02 * m_tight.sum()  # ... around the body (it may peek out as they swing)
    assert (m0 ^ m1).sum() > 20  # the same pose at another time: the sleeves have swung
    np.testing.assert_array_equal(tight.render(q, 0.0)[1], tight.render(q, 0.7)[1])  # tight clothes do not
    by = {p.name: p for p in loose.prims}
    sleeve, cuff = by["left_upper_arm"], by["left_forearm"]
    assert sleeve.r1 == sleeve.r0 and cuff.r1 > cuff.r0  # straight above the elbow, flared toward the wrist
    assert sleeve.scale[0] > next(p for p in tight.prims if p.name == "left_upper_arm").scale[0]  # wider
    assert sleeve.sag > 0 and sleeve.swing[0] > 0  # sagging, swinging
    assert by["skull_1"].sag == 0 and by["left_hand_link"].scale.tolist() == \
        next(p for p in tight.prims if p.name == "left_hand_link").scale.tolist()  # skin is not clothed


def test_ellipsoid_style_draws_every_limb_as_an_ellipsoid(upper_body: Skeleton) -> None:
    cam = default_camera(upper_body, SynthSettings(width=320, height=240))
    r = Renderer(upper_body, cam, seed=0, outfit=Outfit(style="ellipsoids"))
    assert all(p.is_sphere for p in r.prims)
    for q in (upper_body.rest(), upper_body.q_from_dict({"left_shoulder_flexion": 1.5, "right_elbow_flexion": 2.0})):
        _, mask = r.render(q)
        uv = np.rint(cam.project(upper_body.keypoint_positions(q))).astype(int)
        assert mask[uv[:, 1], uv[:, 0]].all()  # the ellipsoids cover the joints
    with pytest.raises(InvalidParameter, match="style must be one of"):
        Outfit(style="meshes")
    with pytest.raises(InvalidParameter, match="looseness"):
        Outfit("loose", 2.0)


def test_skin_tone_and_shirt_options() -> None:
    a = Appearance().with_options(shirt="stripes", skin=6, fit="loose", style="ellipsoids")
    m = a.materials()
    assert m["shirt"].pattern == m["sleeve"].pattern == m["forearm"].pattern == "stripes"
    assert m["skin"].color == SKIN_TONES[5] and m["head"].color == SKIN_TONES[5]
    assert a.outfit == Outfit("loose", 0.3, "ellipsoids")
    with pytest.raises(InvalidParameter, match="skin tone must be 1..6"):
        Appearance().with_options(skin=7)


# ---------------------------------------------------------------------------------------------- presets, random
def test_presets_are_distinct_bodies_within_the_documented_ranges() -> None:
    assert len(PRESETS) >= 8 and PRESETS["model"].body == BodyShape()
    assert len({(json.dumps(p.body.to_json(), sort_keys=True), p.appearance.outfit) for p in PRESETS.values()}) \
        == len(PRESETS)
    assert PRESETS["short"].height_m == pytest.approx(1.50) and PRESETS["tall"].height_m == pytest.approx(1.95)
    assert PRESETS["loose"].appearance.outfit.fit == "loose"
    assert PRESETS["ellipsoids"].appearance.outfit.style == "ellipsoids"
    for p in PRESETS.values():
        assert HEIGHT_RANGE[0] - 1e-9 <= p.height_m <= HEIGHT_RANGE[1] + 1e-9
        assert all(0.9 - 1e-9 <= v <= 1.1 + 1e-9 for v in p.body.lengths.values())
        assert all(0.7 - 1e-9 <= v <= 1.3 + 1e-9 for v in p.body.girths.values())


def test_random_people_cover_the_ranges_and_repeat_by_seed() -> None:
    people = [random_person(s) for s in range(60)]
    assert random_person(7) == people[7] and random_person(8) != people[7]
    heights = [p.height_m for p in people]
    assert HEIGHT_RANGE[0] <= min(heights) < 1.6 and 1.85 < max(heights) <= HEIGHT_RANGE[1] + 1e-3
    for p in people:
        assert set(p.body.lengths) == set(SEGMENTS) and set(p.body.girths) == set(GIRTHS)
        assert all(LENGTH_RANGE[0] - 1e-3 <= v <= LENGTH_RANGE[1] + 1e-3 for v in p.body.lengths.values())
        assert all(GIRTH_RANGE[0] - 1e-3 <= v <= GIRTH_RANGE[1] + 1e-3 for v in p.body.girths.values())
    assert {p.appearance.outfit.fit for p in people} == {"tight", "loose"}
    assert {p.appearance.outfit.style for p in people} == {"capsules", "ellipsoids"}
    assert {p.appearance.top.pattern for p in people} == {"checks", "stripes", "plain"}
    assert len({p.appearance.skin for p in people}) == len(SKIN_TONES)


# ---------------------------------------------------------------------------------------------- CLI
@pytest.mark.slow
def test_cli_bodies(tmp_path: Path) -> None:
    from humim.cli import main

    common = ["--seconds", "0.3", "--fps", "10", "--width", "64", "--height", "48", "--video", "png", "--quiet",
              "--motion", "rest"]
    assert main(["synth", str(tmp_path / "p"), "--body-preset", "broad", *common]) == 0
    assert BodyShape.load(tmp_path / "p" / "truth_body.json") == PRESETS["broad"].body
    assert main(["synth", str(tmp_path / "r"), "--random-body", "4", "--clothes", "loose", *common]) == 0
    meta = json.loads((tmp_path / "r" / "synth.json").read_text())
    assert meta["appearance"]["outfit"]["fit"] == "loose"
    assert BodyShape.load(tmp_path / "r" / "truth_body.json") == random_person(4).body
    body = BodyShape(1.05, {"forearm": 1.08}, {"arm": 1.2})
    body.save(tmp_path / "body.json")
    assert main(["synth", str(tmp_path / "b"), "--body", str(tmp_path / "body.json"), *common]) == 0
    assert BodyShape.load(tmp_path / "b" / "truth_body.json") == body
    load_clip(tmp_path / "b")
    assert main(["synth", str(tmp_path / "x"), "--body-preset", "tall", "--random-body", "1", *common]) == 1
    assert main(["synth", str(tmp_path / "y"), "--body-preset", "giant", *common]) == 1
