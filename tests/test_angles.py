"""Clinical angles (humim.angles): closed forms on the default model, ISB decomposition against scipy,
left/right symmetry, keypoints vs frames, and independence from the URDF's joint split."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from humim.angles import (
    ANGLE_NAMES,
    AngleSeries,
    KeypointMap,
    SegmentMap,
    angles_from_keypoints,
    angles_from_q,
    body_axes,
    compute_angles,
    humerothoracic,
    neutral_keypoints,
    read_map,
    segment_rotations_from_q,
)
from humim.exceptions import HumimWarning, InvalidFrame, InvalidParameter
from humim.export import PoseTrack
from humim.skeleton import Skeleton

#: Closed forms on the default model are exact up to float64 rounding through FK and atan2.
EXACT_DEG = 1e-6
#: Angles of two models solved to the same posture by least squares (residual ~1e-12 rad).
SOLVED_DEG = 1e-5


def q_of(sk: Skeleton, **deg: float) -> np.ndarray:
    """Joint vector with the given joints in degrees, the others zero (anatomical neutral)."""
    return sk.q_from_dict({k: math.radians(v) for k, v in deg.items()}, base=np.zeros(sk.nq))


def angles_at(sk: Skeleton, q: np.ndarray) -> dict[str, float]:
    a = angles_from_q(sk, q[None])
    return {n: float(a[n][0]) for n in a.names}


def test_neutral_is_zero(upper_body):
    a = angles_at(upper_body, np.zeros(upper_body.nq))
    for n, v in a.items():
        if "plane_of_elevation" in n:
            assert math.isnan(v), "plane of elevation is undefined with the arm hanging"
        else:
            assert abs(v) < EXACT_DEG, n


@pytest.mark.parametrize("side", ["left", "right"])
def test_pure_flexion_90(upper_body, side):
    a = angles_at(upper_body, q_of(upper_body, **{f"{side}_shoulder_flexion": 90}))
    assert a[f"{side}_shoulder_flexion"] == pytest.approx(90, abs=EXACT_DEG)
    assert a[f"{side}_shoulder_abduction"] == pytest.approx(0, abs=EXACT_DEG)
    assert a[f"{side}_shoulder_internal_rotation"] == pytest.approx(0, abs=EXACT_DEG)
    assert a[f"{side}_shoulder_plane_of_elevation"] == pytest.approx(90, abs=EXACT_DEG)
    assert a[f"{side}_shoulder_elevation"] == pytest.approx(90, abs=EXACT_DEG)


@pytest.mark.parametrize("side", ["left", "right"])
def test_pure_abduction_90_and_extension(upper_body, side):
    a = angles_at(upper_body, q_of(upper_body, **{f"{side}_shoulder_abduction": 90}))
    assert a[f"{side}_shoulder_abduction"] == pytest.approx(90, abs=EXACT_DEG)
    assert a[f"{side}_shoulder_flexion"] == pytest.approx(0, abs=EXACT_DEG)
    assert a[f"{side}_shoulder_plane_of_elevation"] == pytest.approx(0, abs=EXACT_DEG)
    a = angles_at(upper_body, q_of(upper_body, **{f"{side}_shoulder_flexion": -40}))
    assert a[f"{side}_shoulder_flexion"] == pytest.approx(-40, abs=EXACT_DEG)
    a = angles_at(upper_body, q_of(upper_body, **{f"{side}_shoulder_abduction": -20}))
    assert a[f"{side}_shoulder_abduction"] == pytest.approx(-20, abs=EXACT_DEG)


@pytest.mark.parametrize("side", ["left", "right"])
def test_rotation_elbow_forearm(upper_body, side):
    # internal rotation with the arm hanging: ISB Y-X-Y is in gimbal lock here, the twist is not
    q = q_of(upper_body, **{f"{side}_shoulder_rotation": 30, f"{side}_elbow_flexion": 60,
                            f"{side}_forearm_rotation": -50})
    a = angles_at(upper_body, q)
    assert a[f"{side}_shoulder_internal_rotation"] == pytest.approx(30, abs=EXACT_DEG)
    assert a[f"{side}_elbow_flexion"] == pytest.approx(60, abs=EXACT_DEG)
    assert a[f"{side}_forearm_pronation"] == pytest.approx(-50, abs=EXACT_DEG)  # supination 50
    # external rotation at 90 deg abduction (the clinical test position)
    q = q_of(upper_body, **{f"{side}_shoulder_abduction": 90, f"{side}_shoulder_rotation": -60,
                            f"{side}_elbow_flexion": 90})
    a = angles_at(upper_body, q)
    assert a[f"{side}_shoulder_internal_rotation"] == pytest.approx(-60, abs=EXACT_DEG)
    assert a[f"{side}_shoulder_abduction"] == pytest.approx(90, abs=EXACT_DEG)


def test_trunk_and_neck(upper_body):
    a = angles_at(upper_body, q_of(upper_body, lumbar_flexion=30, lumbar_lateral=15, lumbar_rotation=-20,
                                   neck_flexion=-25, neck_lateral=-10, neck_rotation=40))
    assert a["trunk_flexion"] == pytest.approx(30, abs=EXACT_DEG)
    assert a["trunk_lateral_bend"] == pytest.approx(15, abs=EXACT_DEG)
    assert a["trunk_rotation"] == pytest.approx(-20, abs=EXACT_DEG)
    assert a["neck_flexion"] == pytest.approx(-25, abs=EXACT_DEG)
    assert a["neck_lateral_bend"] == pytest.approx(-10, abs=EXACT_DEG)
    assert a["neck_rotation"] == pytest.approx(40, abs=EXACT_DEG)
    # arm angles are humerothoracic: bending the trunk alone leaves them at zero
    for s in ("left", "right"):
        assert a[f"{s}_shoulder_flexion"] == pytest.approx(0, abs=EXACT_DEG)
        assert a[f"{s}_shoulder_elevation"] == pytest.approx(0, abs=EXACT_DEG)
    # physical directions: trunk flexion moves the neck forward, right bend moves it right (-y)
    kp = upper_body.frame_positions(q_of(upper_body, lumbar_flexion=30), ["neck"])[0]
    assert kp[0] > 0.1
    kp = upper_body.frame_positions(q_of(upper_body, lumbar_lateral=15), ["neck"])[0]
    assert kp[1] < -0.05


def test_humerothoracic_matches_scipy_yxy(rng):
    """ISB Y-X-Y angles against scipy's intrinsic 'YXY' Euler angles; clinical derivations from them."""
    R = Rotation.random(200, random_state=1).as_matrix()
    yxy = Rotation.from_matrix(R).as_euler("YXY", degrees=True)  # R = Ry(phi) Rx(alpha) Ry(psi)
    keep = (np.abs(yxy[:, 1]) > 10) & (np.abs(yxy[:, 1]) < 170)
    R, yxy = R[keep], yxy[keep]
    # choose the scipy branch with alpha = -elevation <= 0 (ISB: elevation is a negative X rotation)
    flip = yxy[:, 1] > 0
    yxy[flip] = np.c_[yxy[flip, 0] + 180, -yxy[flip, 1], yxy[flip, 2] + 180]
    wrap = lambda a: (a + 180) % 360 - 180  # noqa: E731
    h = humerothoracic(R)
    np.testing.assert_allclose(h["elevation"], -yxy[:, 1], atol=1e-8)
    np.testing.assert_allclose(wrap(h["plane_of_elevation"] - yxy[:, 0]), 0, atol=1e-8)
    np.testing.assert_allclose(wrap(h["isb_axial_rotation"] - yxy[:, 2]), 0, atol=1e-8)
    np.testing.assert_allclose(wrap(h["internal_rotation"] - (yxy[:, 0] + yxy[:, 2])), 0, atol=1e-7)
    phi, el = np.radians(yxy[:, 0]), -yxy[:, 1]
    np.testing.assert_allclose(h["flexion"], el * np.sin(phi), atol=1e-8)
    np.testing.assert_allclose(h["abduction"], el * np.cos(phi), atol=1e-8)


def _mirror_q(sk: Skeleton, q: np.ndarray) -> np.ndarray:
    """The sagittal mirror image of a posture of the default model (its left/right axes are mirrored)."""
    out = q.copy()
    for i, n in enumerate(sk.joint_names):
        if n.startswith("left_"):
            out[i] = q[sk.joint_index("right_" + n[5:])]
        elif n.startswith("right_"):
            out[i] = q[sk.joint_index("left_" + n[6:])]
        elif n.endswith(("_lateral", "_rotation")):
            out[i] = -q[i]
    return out


def test_left_right_symmetry(upper_body, rng):
    """Mirrored postures swap left and right angles and negate midline lateral bend and rotation."""
    Q = upper_body.random(rng, 40) * 0.7
    A = angles_from_q(upper_body, Q)
    B = angles_from_q(upper_body, np.array([_mirror_q(upper_body, q) for q in Q]))
    for n in ANGLE_NAMES:
        if n.startswith("left_"):
            m, sign = "right_" + n[5:], 1
        elif n.startswith("right_"):
            m, sign = "left_" + n[6:], 1
        else:
            m, sign = n, (-1 if n.endswith(("lateral_bend", "rotation")) else 1)
        np.testing.assert_allclose(A[n], sign * B[m], atol=1e-6, err_msg=n)


def test_keypoints_agree_with_frames(upper_body, rng):
    """With an upright trunk the keypoint definitions reproduce the frame-based arm angles exactly."""
    sk = upper_body
    arm = [f"{s}_{j}" for s in ("left", "right") for j in ("shoulder_flexion", "shoulder_abduction",
                                                            "shoulder_rotation", "elbow_flexion",
                                                            "forearm_rotation", "wrist_flexion")]
    idx = [sk.joint_index(n) for n in arm]
    Q = np.zeros((60, sk.nq))
    Q[:, idx] = sk.random(rng, 60)[:, idx]
    el = [sk.joint_index(f"{s}_elbow_flexion") for s in ("left", "right")]
    Q[:, el] = rng.uniform(math.radians(30), math.radians(140), (60, 2))
    names = list(sk.keypoints)
    kp = np.array([sk.keypoint_positions(q) for q in Q])
    F = angles_from_q(sk, Q)
    K = angles_from_keypoints(kp, names, neutral=neutral_keypoints(sk, names))
    for s in ("left", "right"):
        for a in ("shoulder_flexion", "shoulder_abduction", "shoulder_internal_rotation",
                  "shoulder_elevation", "elbow_flexion"):
            np.testing.assert_allclose(K[f"{s}_{a}"], F[f"{s}_{a}"], atol=1e-6, err_msg=f"{s}_{a}")
        assert np.isnan(K[f"{s}_forearm_pronation"]).all()
    # trunk upright: midline angles zero in both
    np.testing.assert_allclose(K["trunk_flexion"], 0, atol=1e-6)
    # pure neck flexion is exact from keypoints (the head axis turns about the neck keypoint)
    q = q_of(sk, neck_flexion=25)
    k1 = angles_from_keypoints(sk.keypoint_positions(q)[None], names, neutral=neutral_keypoints(sk, names))
    assert k1["neck_flexion"][0] == pytest.approx(25, abs=1e-6)
    assert np.isnan(k1["neck_rotation"][0])


def test_keypoint_internal_rotation_undefined_with_straight_elbow(upper_body):
    names = list(upper_body.keypoints)
    q = q_of(upper_body, right_shoulder_flexion=40, right_elbow_flexion=5)
    neutral = neutral_keypoints(upper_body, names)
    k = angles_from_keypoints(upper_body.keypoint_positions(q)[None], names, neutral=neutral)
    assert np.isnan(k["right_shoulder_internal_rotation"][0])
    assert k["right_shoulder_flexion"][0] == pytest.approx(40, abs=1e-6)
    k = angles_from_keypoints(upper_body.keypoint_positions(q)[None], names, neutral=neutral,
                              kmap=KeypointMap(min_elbow_flexion_deg=2))
    assert k["right_shoulder_internal_rotation"][0] == pytest.approx(0, abs=1e-6)
    # without calibration the pelvis -> neck line leans back ~2 deg in the default model
    k = angles_from_keypoints(upper_body.keypoint_positions(q)[None], names)
    assert 1.0 < 40 - k["right_shoulder_flexion"][0] < 4.0


# -------------------------------------------------------------------------------- non-default URDF
def _joint(name: str, parent: str, child: str, axis: str, xyz: str = "0 0 0", rpy: str = "0 0 0") -> str:
    return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
            '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
            f'<link name="{child}"/>')


def other_urdf() -> str:
    """Same kind of body, other joint split: trunk z-y-x, neck x-z-y, shoulders y-z-x, 3-DoF elbows
    (a spherical-like triple), and link frames rotated away from the anatomical axes at q = 0."""
    j = [
        _joint("w_rot", "base", "w1", "0 0 1", "0 0 0.12", "0.3 -0.2 0.9"),
        _joint("w_flex", "w1", "w2", "0 1 0"),
        _joint("w_lat", "w2", "chest", "1 0 0"),
        _joint("nk_a", "chest", "n1", "1 0 0", "0.1 0.05 0.4", "-0.4 0.1 0.2"),
        _joint("nk_b", "n1", "n2", "0 0 1"),
        _joint("nk_c", "n2", "cranium", "0 1 0"),
    ]
    for s, y in (("left", 0.2), ("right", -0.2)):
        j += [
            _joint(f"{s}_sh_a", "chest", f"{s}_a1", "0 1 0", f"0 {y} 0.35", "0.5 0.2 -0.7"),
            _joint(f"{s}_sh_b", f"{s}_a1", f"{s}_a2", "0 0 1"),
            _joint(f"{s}_sh_c", f"{s}_a2", f"{s}_arm", "1 0 0"),
            _joint(f"{s}_el_a", f"{s}_arm", f"{s}_e1", "1 0 0", "0.1 0.2 -0.2", "1.0 0.3 0.2"),
            _joint(f"{s}_el_b", f"{s}_e1", f"{s}_e2", "0 1 0"),
            _joint(f"{s}_el_c", f"{s}_e2", f"{s}_lower_arm", "0 0 1"),
        ]
    return '<?xml version="1.0"?><robot name="other_split"><link name="base"/>' + "\n".join(j) + "</robot>"


@pytest.fixture(scope="module")
def other_skeleton(tmp_path_factory) -> Skeleton:
    path = Path(tmp_path_factory.mktemp("urdf")) / "other.urdf"
    path.write_text(other_urdf())
    return Skeleton.from_urdf(path, end_effectors={}, keypoints={})


OTHER_MAP = SegmentMap(pelvis="base", thorax="chest", head="cranium", left_humerus="left_arm",
                       right_humerus="right_arm", left_forearm="left_lower_arm",
                       right_forearm="right_lower_arm")


def test_other_urdf_gives_same_clinical_angles(upper_body, other_skeleton, rng):
    """Same physical posture, other joint split and link frames: same clinical angles."""
    seg_b = OTHER_MAP.calibrated(other_skeleton)  # q = 0 is its anatomical neutral posture
    for name in seg_b.frames():
        assert not np.allclose(seg_b.offsets[name], np.eye(3)) or name == "pelvis"
    # default model: its link frames are anatomical at q = 0, calibration is the identity
    for R in SegmentMap().calibrated(upper_body).offsets.values():
        np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    qa_list = [q_of(upper_body, right_shoulder_flexion=90), q_of(upper_body, left_shoulder_abduction=90),
               q_of(upper_body, right_elbow_flexion=60, lumbar_flexion=20, neck_rotation=30)]
    qa_list += list(upper_body.random(rng, 3) * 0.6)
    for qa in qa_list:
        target = segment_rotations_from_q(upper_body, qa[None])
        fids = {s: other_skeleton.frame_id(f) for s, f in seg_b.frames().items()}

        def residual(qb: np.ndarray, target=target, fids=fids) -> np.ndarray:
            other_skeleton.forward(qb)
            r = [(other_skeleton.data.oMf[fid].rotation @ seg_b.offsets[s] - target[s][0]).ravel()
                 for s, fid in fids.items()]
            return np.concatenate(r)

        sol = least_squares(residual, np.full(other_skeleton.nq, 0.05), xtol=1e-15, ftol=1e-15, gtol=1e-15)
        assert np.abs(sol.fun).max() < 1e-9, "posture not reproducible by the other model"
        A = angles_from_q(upper_body, qa[None])
        B = angles_from_q(other_skeleton, sol.x[None], segments=seg_b)
        for n in ANGLE_NAMES:
            np.testing.assert_allclose(B[n], A[n], atol=SOLVED_DEG, err_msg=n)


def test_segment_map_errors(other_skeleton):
    with pytest.raises(InvalidFrame, match="SegmentMap.pelvis: unknown frame 'pelvis'.*chest"):
        angles_from_q(other_skeleton, np.zeros((1, other_skeleton.nq)))  # default names do not exist
    kp = np.zeros((1, 2, 3))
    with pytest.raises(InvalidFrame, match="KeypointMap.pelvis: unknown keypoint 'pelvis'"):
        angles_from_keypoints(kp, ["a", "b"])


def test_compute_angles_auto(upper_body, rng):
    Q = upper_body.random(rng, 5) * 0.5
    kp = np.array([upper_body.keypoint_positions(q) for q in Q])
    tr = PoseTrack(upper_body.joint_names, list(upper_body.keypoints), np.arange(5), np.arange(5) / 30, Q, kp)
    a = compute_angles(tr, upper_body)
    assert isinstance(a, AngleSeries) and a.method == "frames"
    np.testing.assert_allclose(a.time, tr.time)
    b = compute_angles(tr, None)
    assert b.method == "keypoints"
    np.testing.assert_allclose(b["right_elbow_flexion"], a["right_elbow_flexion"], atol=1e-6)


# -------------------------------------------------------------------------------- accuracy benchmark
def _load_benchmark():
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "angles.py"
    spec = importlib.util.spec_from_file_location("humim_bench_angles_test", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_benchmark_truth_vs_truth_plus_noise(tmp_path, capsys):
    bench = _load_benchmark()
    exact = bench.selftest(noise_deg=0.0, seconds=12.0)
    assert exact["method"] == "frames"
    assert max(v for v in exact["mae_deg"].values() if v is not None) < 1e-6
    assert all(r["tracked"] == r["truth"] == 1 for r in exact["repetitions"].values())
    noisy = bench.selftest(noise_deg=3.0, seconds=12.0, seed=1, cutoff=None)
    # elbow flexion is one joint: its MAE is E|N(0, 3 deg)| = 3 sqrt(2/pi) = 2.39 deg (360 frames:
    # standard error 0.1 deg; clamping at the 0 deg limit during rest lowers it a little)
    for s in ("left", "right"):
        assert 1.6 < noisy["mae_deg"][f"{s}_elbow_flexion"] < 2.8
    filtered = bench.selftest(noise_deg=3.0, seconds=12.0, seed=1)
    assert filtered["mae_deg_filtered"]["right_elbow_flexion"] < noisy["mae_deg"]["right_elbow_flexion"]
    out = tmp_path / "b.json"
    args = ["--selftest", "--seconds", "12", "--noise-deg", "2", "--json", str(out), "--check"]
    assert bench.main(args) == 0
    assert "right_shoulder_flexion" in capsys.readouterr().out
    assert json.loads(out.read_text())["all_targets_met"] is True
    # large noise misses the 5 deg target: --check reports it
    assert bench.main(["--selftest", "--seconds", "12", "--noise-deg", "20", "--cutoff", "0", "--check"]) == 1


def test_missing_keypoints_give_nan_not_errors(upper_body):
    names = list(upper_body.keypoints)
    kp = np.array([upper_body.keypoint_positions(upper_body.rest()) for _ in range(3)])
    kp[1] = np.nan  # a lost frame
    kp[2, names.index("left_elbow")] = np.nan  # one lost keypoint
    a = angles_from_keypoints(kp, names)
    assert np.isfinite(a["right_elbow_flexion"][[0, 2]]).all() and np.isnan(a["right_elbow_flexion"][1])
    assert np.isnan(a["left_elbow_flexion"][2]) and np.isnan(a["left_shoulder_flexion"][2])
    assert a["right_elbow_flexion"][0] == pytest.approx(70, abs=1e-6)  # DEFAULT_REST elbow flexion


def test_calibration_at_a_named_neutral(upper_body):
    """Calibrating at a bent posture makes that posture read zero (offsets = its frame rotations)."""
    bent = {"right_elbow_flexion": math.radians(40), "lumbar_flexion": math.radians(10)}
    seg = SegmentMap().calibrated(upper_body, bent)
    q = upper_body.q_from_dict(bent, base=np.zeros(upper_body.nq))
    a = angles_from_q(upper_body, q[None], segments=seg)
    for n in ("trunk_flexion", "right_elbow_flexion", "right_shoulder_flexion"):
        assert a[n][0] == pytest.approx(0, abs=1e-6)


# ------------------------------------------------------------------------------------------ y-up worlds
#: The default body under a root rotated so that its up axis is world +y (x forward, z right).
YUP_ROOT = ('<link name="world_root"/>\n<joint name="yup_root" type="fixed"><parent link="world_root"/>'
            '<child link="pelvis"/><origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/></joint>\n')
#: Body axes (columns forward, left, up) of that world.
YUP_AXES = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def yup_urdf(tmp_dir: Path) -> Path:
    """The default URDF under a y-up root (as /tmp/rb/urdf/yup.urdf of the bug report)."""
    text = Path(Skeleton.default().urdf_path).read_text()
    path = tmp_dir / "yup.urdf"
    path.write_text(text.replace('<link name="pelvis"', YUP_ROOT + '<link name="pelvis"', 1))
    return path


@pytest.fixture(scope="module")
def yup_skeleton(tmp_path_factory) -> Skeleton:
    return Skeleton.from_urdf(yup_urdf(tmp_path_factory.mktemp("yup")), keypoints=Skeleton.default().keypoints)


def track_of(sk: Skeleton, Q: np.ndarray) -> PoseTrack:
    kp = np.array([sk.keypoint_positions(q) for q in Q])
    return PoseTrack(sk.joint_names, list(sk.keypoints), np.arange(len(Q)), np.arange(len(Q)) / 25.0, Q, kp)


def test_yup_world_gives_the_zup_angles(upper_body, yup_skeleton, rng):
    """Same motion in a y-up URDF world: same angles by frames and by keypoints (was -80..-12 deg shoulder
    abduction by keypoints against 9..77 by frames); the up axis is read from the data."""
    assert yup_skeleton.joint_names == upper_body.joint_names
    Q = upper_body.random(rng, 12) * 0.6
    Q[:, upper_body.joint_index("right_shoulder_abduction")] = np.linspace(0.2, 1.3, len(Q))
    tz, ty = track_of(upper_body, Q), track_of(yup_skeleton, Q)
    np.testing.assert_array_equal(body_axes(tz.keypoints, tz.keypoint_names), np.eye(3))
    np.testing.assert_array_equal(body_axes(ty.keypoints, ty.keypoint_names), YUP_AXES)
    neutral = neutral_keypoints(yup_skeleton, ty.keypoint_names)
    np.testing.assert_array_equal(body_axes(ty.keypoints, ty.keypoint_names, neutral=neutral), YUP_AXES)
    for method in ("frames", "keypoints"):
        az = compute_angles(tz, upper_body, method=method)
        ay = compute_angles(ty, yup_skeleton, method=method)
        np.testing.assert_allclose(ay.values, az.values, atol=1e-6, equal_nan=True, err_msg=method)
    np.testing.assert_allclose(compute_angles(ty).values, compute_angles(tz).values, atol=1e-6, equal_nan=True)
    assert compute_angles(ty, yup_skeleton, method="keypoints")["right_shoulder_abduction"].min() > 0


def test_zup_default_results_unchanged(upper_body, rng):
    """The default model in its z-up world: axes exactly identity, angles bit for bit the axes-free ones."""
    tr = track_of(upper_body, upper_body.random(rng, 6) * 0.6)
    axes = body_axes(tr.keypoints, tr.keypoint_names, neutral=neutral_keypoints(upper_body, tr.keypoint_names))
    np.testing.assert_array_equal(axes, np.eye(3))
    neutral = neutral_keypoints(upper_body, tr.keypoint_names)
    old = angles_from_keypoints(tr.keypoints, tr.keypoint_names, tr.time, neutral=neutral)
    np.testing.assert_array_equal(compute_angles(tr, upper_body, method="keypoints").values, old.values)
    old = angles_from_q(upper_body, tr.q, tr.time)
    np.testing.assert_array_equal(compute_angles(tr, upper_body, method="frames").values, old.values)


def test_tilted_body_is_reported(upper_body):
    tr = track_of(upper_body, np.zeros((2, upper_body.nq)))
    R = Rotation.from_euler("y", 40, degrees=True).as_matrix()
    with pytest.warns(HumimWarning, match=r"up direction \(pelvis -> neck\) is \d+ deg from the nearest world "
                                          r"axis \+z"):
        body_axes(tr.keypoints @ R.T, tr.keypoint_names)
    assert body_axes(tr.keypoints, ["a"] * len(tr.keypoint_names)) is None  # no pelvis / neck: caller assumes z up


# ------------------------------------------------------------------------------------------ maps from JSON
def test_maps_from_json(tmp_path, other_skeleton):
    seg = read_map(SegmentMap, '{"pelvis": "base", "thorax": "chest", "head": null}', "--segments")
    assert (seg.pelvis, seg.thorax, seg.head, seg.left_humerus) == ("base", "chest", None, "left_upper_arm")
    (tmp_path / "k.json").write_text(json.dumps({"neck": "c7", "min_elbow_flexion_deg": 10}))
    km = read_map(KeypointMap, str(tmp_path / "k.json"), "--keypoint-map")
    assert (km.neck, km.pelvis, km.min_elbow_flexion_deg) == ("c7", "pelvis", 10)
    with pytest.raises(InvalidParameter, match=r"--segments: unknown field 'torso'; valid fields: pelvis, thorax"):
        read_map(SegmentMap, '{"torso": "chest"}', "--segments")
    with pytest.raises(InvalidParameter, match=r"--segments: 'thorax' must be a name, got None"):
        read_map(SegmentMap, '{"thorax": null}', "--segments")
    with pytest.raises(InvalidParameter, match=r"--keypoint-map: not a JSON object or a JSON file"):
        read_map(KeypointMap, "neck=c7", "--keypoint-map")
    with pytest.raises(InvalidParameter, match=r"offsets\['thorax'\] must be a 3x3"):
        SegmentMap.from_json({"offsets": {"thorax": [1, 0, 0]}})
    m = SegmentMap.from_json({**OTHER_MAP.frames(), "offsets": {"thorax": np.eye(3).tolist()}})
    m.check(other_skeleton)
    np.testing.assert_array_equal(m.offsets["thorax"], np.eye(3))


def test_auto_falls_back_to_keypoints_then_names_both(other_skeleton, rng):
    """A skeleton without humim's frame names: auto uses keypoints (warned); without their names either,
    the error names the frame and the keypoint missing."""
    Q = other_skeleton.random(rng, 4) * 0.5
    sk = Skeleton.default()
    kp = np.array([sk.keypoint_positions(q) for q in sk.random(rng, 4) * 0.5])
    tr = PoseTrack(other_skeleton.joint_names, list(sk.keypoints), np.arange(4), np.arange(4) / 25, Q, kp)
    with pytest.warns(HumimWarning, match=r"frame-based angles not possible \(SegmentMap.pelvis: unknown frame"):
        a = compute_angles(tr, other_skeleton)
    assert a.method == "keypoints"
    tr.keypoint_names = [f"k{i}" for i in range(len(tr.keypoint_names))]
    with pytest.raises(InvalidFrame, match=r"frame-based angles: SegmentMap.pelvis: unknown frame 'pelvis'.*"
                                           r"keypoint-based angles: KeypointMap.pelvis: unknown keypoint"):
        compute_angles(tr, other_skeleton)
    assert compute_angles(tr, other_skeleton, segments=OTHER_MAP).method == "frames"


def test_angle_sd_matches_sampling(upper_body):
    """First-order propagation of independent joint sd against the spread of the angles of sampled poses:
    for sd of 1 deg the linearisation error is O(sd^2) relative, well under the 5 % tolerance (4000 samples:
    the sampled sd itself is within ~2.2 % at 2 sigma)."""
    from humim.angles import angle_sd_from_q

    sk = upper_body.copy()
    rng = np.random.default_rng(3)
    q = sk.q_from_dict({"left_shoulder_abduction": 0.9, "left_elbow_flexion": 0.7, "right_shoulder_flexion": 0.6,
                        "right_elbow_flexion": 1.0, "neck_flexion": 0.2, "lumbar_flexion": 0.1})
    sd = np.full(sk.nq, np.radians(1.0))
    sd[sk.joint_index("left_wrist_flexion")] = 0.0  # a joint known exactly adds nothing
    got = angle_sd_from_q(sk, q[None], sd[None])
    samples = q + rng.normal(0, 1, (4000, sk.nq)) * sd
    a = angles_from_q(sk, samples)
    spread = np.nanstd(a.values, axis=0)
    names = ["trunk_flexion", "neck_flexion", "left_shoulder_abduction", "left_elbow_flexion",
             "right_shoulder_flexion", "right_elbow_flexion", "left_shoulder_internal_rotation"]
    for n in names:
        assert got[n][0] == pytest.approx(spread[a.names.index(n)], rel=0.05), n
    # a non-finite joint value or sd: NaN for the angles it moves, the others kept
    bad = sd.copy()
    bad[sk.joint_index("right_elbow_flexion")] = np.nan
    out = angle_sd_from_q(sk, np.stack([q, q]), np.stack([sd, bad]))
    assert np.isnan(out["right_elbow_flexion"][1]) and np.isfinite(out["left_elbow_flexion"][1])
    assert out["right_elbow_flexion"][0] == pytest.approx(got["right_elbow_flexion"][0])


def test_frames_without_a_pose_give_nan_angles_silently(upper_body):
    """poses.csv withholds the pose of a frame without a person (a NaN row): its angles are NaN, the other
    frames' unchanged, and no RuntimeWarning from the rotation conversions."""
    import warnings

    sk = upper_body.copy()
    q = sk.rest() + 0.2
    q = sk.clamp(q)
    ref = angles_from_q(sk, q[None]).values[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = angles_from_q(sk, np.stack([q, np.full(sk.nq, np.nan), q])).values
    assert np.all(np.isnan(got[1]))
    np.testing.assert_allclose(got[[0, 2]], np.stack([ref, ref]), equal_nan=True)
