"""Exports (humim.formats, humim export): angles.csv, OpenSim TRC and BVH read back by independent parsers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from helpers import finished

from humim.angles import compute_angles
from humim.cli import main
from humim.exceptions import HumimWarning, InvalidParameter
from humim.export import PoseTrack, read_poses, write_json, write_poses
from humim.formats import WORLD_TO_YUP, read_angles_csv, write_bvh, write_trc
from humim.skeleton import Skeleton

FPS = 25.0
#: BVH values are written with 6 decimals (cm): FK reproduces keypoints to ~1e-5 cm; 1 mm is the brief's bar.
BVH_TOL_CM = 0.1


def exercise_track(sk: Skeleton, rng: np.random.Generator, n: int = 100) -> PoseTrack:
    """A varied motion of the default model: every joint moves smoothly (random phases) within limits."""
    t = np.arange(n) / FPS
    lo, hi = sk.lower, sk.upper
    mid, amp = 0.5 * (lo + hi), 0.4 * (hi - lo)
    phase = rng.uniform(0, 2 * np.pi, sk.nq)
    freq = rng.uniform(0.2, 0.8, sk.nq)
    Q = mid + amp * np.sin(2 * np.pi * freq * t[:, None] + phase)
    kp = np.array([sk.keypoint_positions(q) for q in Q])
    return PoseTrack(sk.joint_names, list(sk.keypoints), np.arange(n), t, Q, kp)


@pytest.fixture
def result(tmp_path, upper_body, rng) -> Path:
    tr = exercise_track(upper_body, rng)
    write_poses(tmp_path / "poses.csv", tr)
    write_json(tmp_path / "summary.json", finished(len(tr), tracker="test", fps_video=FPS))
    return tmp_path


# ------------------------------------------------------------------------------------------ TRC
def parse_trc(path: Path) -> dict:
    lines = path.read_text().split("\n")
    first = lines[0].split("\t")
    keys, vals = lines[1].split("\t"), lines[2].split("\t")
    header = dict(zip(keys, vals, strict=True))
    names = [c for c in lines[3].split("\t")[2:] if c]
    xyz = lines[4].split("\t")[2:]
    rows = [ln.split("\t") for ln in lines[6:] if ln.strip()]
    data = np.array([[float(v) for v in r] for r in rows])
    return {"first": first, "header": header, "names": names, "xyz": xyz, "blank": lines[5], "data": data}


def test_trc_header_units_rate_values(result, upper_body):
    assert main(["export", str(result), "--format", "trc"]) == 0
    tr = read_poses(result)
    p = parse_trc(result / "markers.trc")
    assert p["first"][:3] == ["PathFileType", "4", "(X/Y/Z)"]
    h = p["header"]
    assert list(h) == ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
                       "OrigDataStartFrame", "OrigNumFrames"]
    assert float(h["DataRate"]) == FPS == float(h["CameraRate"]) == float(h["OrigDataRate"])
    assert int(h["NumFrames"]) == len(tr) == int(h["OrigNumFrames"]) and int(h["OrigDataStartFrame"]) == 1
    assert int(h["NumMarkers"]) == len(tr.keypoint_names) and h["Units"] == "mm"
    assert p["names"] == tr.keypoint_names
    assert p["xyz"][:4] == ["X1", "Y1", "Z1", "X2"] and p["blank"] == ""
    d = p["data"]
    np.testing.assert_array_equal(d[:, 0], np.arange(1, len(tr) + 1))
    np.testing.assert_allclose(d[:, 1], np.arange(len(tr)) / FPS, atol=1e-6)
    # y-up, mm: X = x forward, Y = z up, Z = -y (right)
    m = d[:, 2:].reshape(len(tr), -1, 3)
    np.testing.assert_allclose(m[..., 0], 1000 * tr.keypoints[..., 0], atol=1e-4)
    np.testing.assert_allclose(m[..., 1], 1000 * tr.keypoints[..., 2], atol=1e-4)
    np.testing.assert_allclose(m[..., 2], -1000 * tr.keypoints[..., 1], atol=1e-4)
    # a known point: the head of the neutral default model is ~0.71 m above the pelvis
    one = result / "one.trc"
    neutral = upper_body.keypoint_positions(np.zeros(upper_body.nq))[None]
    write_trc(one, neutral, list(upper_body.keypoints), 30.0)
    q = parse_trc(one)
    head = q["data"][0, 2:5]
    assert head[1] == pytest.approx(708.75, abs=0.01) and head[2] == pytest.approx(0.0, abs=1e-6)
    left_sh = q["data"][0, 2 + 3 * list(upper_body.keypoints).index("left_shoulder"):][:3]
    assert left_sh[2] < -150  # the left shoulder is on the -Z (left) side in OpenSim axes


# ------------------------------------------------------------------------------------------ BVH
def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def parse_bvh(path: Path) -> tuple[list[dict], float, np.ndarray]:
    """Independent minimal BVH reader: joints (name, parent, offset, channels, end site), frame time, data."""
    tok = path.read_text().split()
    i = 0
    joints: list[dict] = []
    stack: list[int] = []
    assert tok[0] == "HIERARCHY"
    i = 1
    while tok[i] != "MOTION":
        w = tok[i]
        if w in ("ROOT", "JOINT"):
            parent = stack[-1] if stack else -1
            joints.append({"name": tok[i + 1], "parent": parent, "channels": [], "end": None})
            i += 2
        elif w == "End":
            assert tok[i + 1] == "Site" and tok[i + 2] == "{" and tok[i + 3] == "OFFSET"
            joints[stack[-1]]["end"] = np.array([float(v) for v in tok[i + 4: i + 7]])
            assert tok[i + 7] == "}"
            i += 8
        elif w == "{":
            stack.append(len(joints) - 1)
            i += 1
        elif w == "}":
            stack.pop()
            i += 1
        elif w == "OFFSET":
            joints[-1]["offset"] = np.array([float(v) for v in tok[i + 1: i + 4]])
            i += 4
        elif w == "CHANNELS":
            n = int(tok[i + 1])
            joints[-1]["channels"] = tok[i + 2: i + 2 + n]
            i += 2 + n
        else:
            raise AssertionError(f"unexpected token {w!r}")
    assert tok[i + 1] == "Frames:" and tok[i + 3] == "Frame" and tok[i + 4] == "Time:"
    n_frames, frame_time = int(tok[i + 2]), float(tok[i + 5])
    vals = np.array([float(v) for v in tok[i + 6:]])
    n_ch = sum(len(j["channels"]) for j in joints)
    return joints, frame_time, vals.reshape(n_frames, n_ch)


def bvh_fk(joints: list[dict], frame: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """World positions of every joint and End Site for one MOTION row (channels in file order)."""
    pos, rot, ends = {}, {}, {}
    k = 0
    for idx, j in enumerate(joints):
        R = np.eye(3)
        p = np.zeros(3)
        for ch in j["channels"]:
            v = frame[k]
            k += 1
            if ch.endswith("position"):
                p["XYZ".index(ch[0])] = v
            else:
                R = R @ _rot(ch[0], v)
        if j["parent"] < 0:
            P, Rg = j["offset"] + p, R
        else:
            Rp = rot[j["parent"]]
            P, Rg = pos[j["parent"]] + Rp @ j["offset"], Rp @ R
        pos[idx], rot[idx] = P, Rg
        if j["end"] is not None:
            ends[j["name"]] = P + Rg @ j["end"]
    return {joints[i]["name"]: pos[i] for i in pos}, ends


#: Keypoints of the default model -> (BVH joint, at its origin) or (joint, at its End Site).
DEFAULT_BVH_KEYPOINTS = {
    "pelvis": ("pelvis", "joint"), "neck": ("neck_site", "joint"), "head": ("skull", "end"),
    **{f"{s}_{k}": (f"{s}_{j}", "joint") for s in ("left", "right")
       for k, j in (("shoulder", "upper_arm"), ("elbow", "forearm"), ("wrist", "hand_link"))},
    **{f"{s}_hand": (f"{s}_hand_link", "end") for s in ("left", "right")},
}


def test_bvh_round_trip_reproduces_keypoints(result):
    assert main(["export", str(result), "--format", "bvh"]) == 0
    tr = read_poses(result)
    joints, frame_time, data = parse_bvh(result / "motion.bvh")
    assert frame_time == pytest.approx(1 / FPS, abs=1e-7)
    assert len(data) == len(tr)
    assert joints[0]["parent"] == -1 and joints[0]["channels"][:3] == ["Xposition", "Yposition", "Zposition"]
    for j in joints[1:]:
        assert len(j["channels"]) == 3 and sorted(c[0] for c in j["channels"]) == ["X", "Y", "Z"]
    # rest pose upright in y-up cm: the thorax sits 10 cm above the pelvis (lumbar joint at 0.10 m)
    thorax = next(j for j in joints if j["name"] == "thorax")
    np.testing.assert_allclose(thorax["offset"], [0, 10, 0], atol=1e-6)
    kp_yup_cm = 100 * np.stack([tr.keypoints[..., 0], tr.keypoints[..., 2], -tr.keypoints[..., 1]], axis=-1)
    worst = 0.0
    for t in range(len(tr)):
        pos, ends = bvh_fk(joints, data[t])
        for k, name in enumerate(tr.keypoint_names):
            joint, where = DEFAULT_BVH_KEYPOINTS[name]
            p = pos[joint] if where == "joint" else ends[joint]
            worst = max(worst, float(np.abs(p - kp_yup_cm[t, k]).max()))
    assert worst < BVH_TOL_CM, f"BVH forward kinematics off by {worst:.4f} cm"


def test_bvh_units_metres(tmp_path, upper_body, rng):
    tr = exercise_track(upper_body, rng, n=5)
    write_bvh(tmp_path / "m.bvh", upper_body, tr.q, 50.0, units="m")
    joints, frame_time, data = parse_bvh(tmp_path / "m.bvh")
    assert frame_time == pytest.approx(0.02)
    pos, _ = bvh_fk(joints, data[2])
    np.testing.assert_allclose(pos["left_forearm"], [tr.keypoints[2, 3, 0], tr.keypoints[2, 3, 2],
                                                    -tr.keypoints[2, 3, 1]], atol=1e-5)
    assert tr.keypoint_names[3] == "left_elbow"


# ------------------------------------------------------------------------------------------ angles.csv
def test_angles_csv_round_trip(result, upper_body):
    assert main(["export", str(result), "--format", "angles", "--no-filter"]) == 0
    frames, a = read_angles_csv(result / "angles.csv")
    tr = read_poses(result)
    ref = compute_angles(tr, upper_body)
    assert a.names == ref.names
    np.testing.assert_array_equal(frames, tr.frame)
    np.testing.assert_allclose(a.time, tr.time, atol=1e-6)
    np.testing.assert_allclose(a.values, ref.values, atol=1e-4, equal_nan=True)  # written with 4 decimals
    assert main(["export", str(result), "--format", "angles"]) == 0  # filtered (6 Hz at 25 fps)
    _, f = read_angles_csv(result / "angles.csv")
    assert not np.allclose(f["right_elbow_flexion"], a["right_elbow_flexion"])


def test_export_all_and_errors(result, tmp_path, capsys):
    out = tmp_path / "exports"
    assert main(["export", str(result), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["angles.csv", "markers.trc", "motion.bvh"]
    assert main(["export", str(tmp_path / "nowhere")]) == 1
    assert "nowhere/poses.csv does not exist" in capsys.readouterr().err


TINY_URDF = """<?xml version="1.0"?>
<robot name="tiny">
  <link name="base"/>
  <joint name="a" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0.1 0 0.2" rpy="0.3 0.2 -0.5"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="l1"/>
  <joint name="b" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="l2"/>
  <joint name="c" type="continuous"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.3 -0.1 0.05" rpy="-0.7 0 0.4"/><axis xyz="0 1 0"/></joint>
  <link name="l3"/>
  <joint name="mid_fixed" type="fixed"><parent link="l2"/><child link="mid"/>
    <origin xyz="0.15 0 0.02"/></joint>
  <link name="mid"/>
  <joint name="tip_fixed" type="fixed"><parent link="l3"/><child link="tip"/>
    <origin xyz="0 0 -0.25"/></joint>
  <link name="tip"/>
</robot>
"""


def test_bvh_any_urdf(tmp_path, rng):
    """Rotated joint origins, a continuous joint, a keypoint mid-segment: FK still reproduces frames."""
    path = tmp_path / "tiny.urdf"
    path.write_text(TINY_URDF)
    kps = {"l2": "l2", "mid": "mid", "l3": "l3", "tip": "tip"}
    sk = Skeleton.from_urdf(path, end_effectors={}, keypoints=kps)
    Q = rng.uniform(-2, 2, (20, sk.nq))
    write_bvh(tmp_path / "tiny.bvh", sk, Q, 30.0, units="m")
    joints, _, data = parse_bvh(tmp_path / "tiny.bvh")
    names = [j["name"] for j in joints]
    assert sorted(names) == ["base", "l2", "l3", "mid_site"]  # joints a and b share an origin: one BVH joint
    for t in range(len(Q)):
        pos, ends = bvh_fk(joints, data[t])
        ref = sk.frame_positions(Q[t], ["l2", "mid", "l3", "tip"]) @ WORLD_TO_YUP.T
        np.testing.assert_allclose(pos["l2"], ref[0], atol=1e-5)
        np.testing.assert_allclose(pos["mid_site"], ref[1], atol=1e-5)
        np.testing.assert_allclose(pos["l3"], ref[2], atol=1e-5)
        np.testing.assert_allclose(ends["l3"], ref[3], atol=1e-5)


# ------------------------------------------------------------------------------ other worlds, other skeletons
def test_yup_world_exports_upright(tmp_path, upper_body, rng, capsys):
    """A URDF whose world is y up: TRC and BVH are the z-up model's (upright), not lying flat; the
    default z-up export is unchanged (WORLD_TO_YUP, the tests above)."""
    from test_angles import yup_urdf
    from test_report import make_clip

    ysk = Skeleton.from_urdf(yup_urdf(tmp_path), keypoints=upper_body.keypoints)
    tz = exercise_track(upper_body, rng, 30)
    ty = PoseTrack(ysk.joint_names, list(ysk.keypoints), tz.frame, tz.time, tz.q,
                   np.array([ysk.keypoint_positions(q) for q in tz.q]))
    for name, tr in (("z", tz), ("y", ty)):
        write_poses(tmp_path / name / "poses.csv", tr)
        write_json(tmp_path / name / "summary.json", finished(len(tr), fps_video=FPS))
    clip = make_clip(tmp_path / "clip", 30, urdf=str(ysk.urdf_path))
    assert main(["export", str(tmp_path / "z")]) == 0
    assert main(["export", str(tmp_path / "y"), "--clip", str(clip)]) == 0
    assert "warning" not in capsys.readouterr().err
    z, y = parse_trc(tmp_path / "z" / "markers.trc"), parse_trc(tmp_path / "y" / "markers.trc")
    np.testing.assert_allclose(y["data"], z["data"], atol=2e-5)  # mm, 5 decimals
    head, pelvis = (2 + 3 * z["names"].index(n) for n in ("head", "pelvis"))
    up = np.mean(y["data"][:, head:head + 3] - y["data"][:, pelvis:pelvis + 3], axis=0)
    assert up[1] > 300 and up[1] > np.abs(up[[0, 2]]).max()  # Y up: the head above the pelvis (flat: Y ~ 0)
    jz, _, dz = parse_bvh(tmp_path / "z" / "motion.bvh")
    jy, _, dy = parse_bvh(tmp_path / "y" / "motion.bvh")
    for t in (0, 17):
        pz, ez = bvh_fk(jz, dz[t])
        py, ey = bvh_fk(jy, dy[t])
        for n in ("left_forearm", "skull"):
            np.testing.assert_allclose(py[n], pz[n], atol=1e-4)


def test_export_all_writes_what_it_can(tmp_path, capsys):
    """A skeleton without humim's segment / keypoint names: ``--format all`` writes markers.trc and
    motion.bvh and says why angles.csv is missing (was: SegmentMap.thorax: unknown frame, nothing
    written); ``--segments`` names the frames; ``--format angles`` alone is an error."""
    from test_report import make_clip, renamed_model

    urdf, kps = renamed_model(tmp_path / "model")
    sk = Skeleton.from_urdf(urdf, keypoints=kps)
    tr = exercise_track(sk, np.random.default_rng(3), 20)
    write_poses(tmp_path / "r" / "poses.csv", tr)
    clip = make_clip(tmp_path / "clip", 20, urdf=str(urdf), keypoints=kps)
    write_json(tmp_path / "r" / "summary.json", finished(len(tr), fps_video=FPS, clip=str(clip)))
    assert main(["export", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err
    assert "angles.csv not written: clinical angles not computed: frame-based angles: SegmentMap.thorax: " \
           "unknown frame 'thorax'" in err and "--segments" in err
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["markers.trc", "motion.bvh", "poses.csv",
                                                                 "summary.json"]
    assert main(["export", str(tmp_path / "r"), "--format", "angles"]) == 1
    assert "error: clinical angles not computed" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "r"), "--format", "angles", "--segments", '{"thorax": "chest"}']) == 0
    _, a = read_angles_csv(tmp_path / "r" / "angles.csv")
    assert np.isfinite(a["right_shoulder_flexion"]).all()


def test_bvh_fills_missing_values_by_interpolation(tmp_path, upper_body, rng):
    """NaN joint values (a lost or dropped frame) would make the BVH's rotations undefined: they are
    interpolated linearly between the frames around them (np.interp as the reference), warned."""
    tr = exercise_track(upper_body, rng, n=8)
    Q = tr.q.copy()
    j = upper_body.joint_index("left_elbow_flexion")
    Q[3:5, j] = np.nan
    ref = tr.q.copy()
    ref[3:5, j] = np.interp([3, 4], [2, 5], tr.q[[2, 5], j])
    with pytest.warns(HumimWarning, match=r"2 missing joint value\(s\) in 2 of 8 frame\(s\) interpolated"):
        write_bvh(tmp_path / "gap.bvh", upper_body, Q, 25.0)
    write_bvh(tmp_path / "ref.bvh", upper_body, ref, 25.0)
    assert (tmp_path / "gap.bvh").read_text() == (tmp_path / "ref.bvh").read_text()
    with pytest.raises(InvalidParameter, match="no frame to write"):
        write_bvh(tmp_path / "none.bvh", upper_body, np.zeros((0, upper_body.nq)), 25.0)
    assert not (tmp_path / "none.bvh").exists()
