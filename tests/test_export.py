"""poses.csv reading (humim.export.read_poses): column split by names, damaged and edited files."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from humim.exceptions import ClipError, HumimWarning
from humim.export import PoseTrack, read_poses, write_json, write_poses


def track(joints: list[str], keypoints: list[str], n: int = 6) -> PoseTrack:
    rng = np.random.default_rng(1)
    return PoseTrack(joints, keypoints, np.arange(n), np.arange(n) / 10.0, rng.uniform(-1, 1, (n, len(joints))),
                     rng.uniform(-1, 1, (n, len(keypoints), 3)))


def same(a: PoseTrack, b: PoseTrack) -> None:
    assert (a.joint_names, a.keypoint_names) == (b.joint_names, b.keypoint_names)
    np.testing.assert_array_equal(a.frame, b.frame)
    np.testing.assert_allclose(a.q, b.q, rtol=1e-8)
    np.testing.assert_allclose(a.keypoints, b.keypoints, rtol=1e-8)


def test_joints_named_like_keypoint_triples(tmp_path):
    """cervical_x, _y, _z joints (converted mocap skeletons) are joints, not a keypoint."""
    mid = track(["lumbar", "cervical_x", "cervical_y", "cervical_z", "left_elbow"], ["head", "pelvis"])
    write_poses(tmp_path / "poses.csv", mid)
    same(read_poses(tmp_path), mid)  # the trailing run of triples only: no summary needed
    last = track(["lumbar", "cervical_x", "cervical_y", "cervical_z"], ["head", "pelvis"])
    write_poses(tmp_path / "poses.csv", last)
    assert read_poses(tmp_path).keypoint_names == ["cervical", "head", "pelvis"]  # ambiguous without names
    same(read_poses(tmp_path / "poses.csv", joint_names=last.joint_names), last)
    same(read_poses(tmp_path, keypoint_names=["head", "pelvis"]), last)
    write_json(tmp_path / "summary.json", {"joint_names": last.joint_names, "keypoint_names": ["head", "pelvis"]})
    same(read_poses(tmp_path), last)
    write_json(tmp_path / "summary.json", {"joint_names": ["lumbar", "neck"]})
    with pytest.raises(ClipError, match=r"column 4 is 'cervical_x', expected 'neck' .*summary.json"):
        read_poses(tmp_path)


def test_truncated_last_line_keeps_complete_rows(tmp_path):
    tr = track(["a", "b"], ["head"])
    write_poses(tmp_path / "poses.csv", tr)
    p = tmp_path / "poses.csv"
    p.write_bytes(p.read_bytes()[:-15])  # like `head -c -15`: the last line cut mid-row
    with pytest.warns(HumimWarning, match=r"poses.csv: line 7 is incomplete.*dropped, 5 complete rows kept"):
        got = read_poses(tmp_path)
    assert len(got) == 5
    np.testing.assert_allclose(got.q, tr.q[:5], rtol=1e-8)


def test_bom_and_crlf_accepted(tmp_path):
    tr = track(["a"], ["head"])
    write_poses(tmp_path / "poses.csv", tr)
    p = tmp_path / "poses.csv"
    p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())  # Excel's "CSV UTF-8"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        same(read_poses(tmp_path), tr)


@pytest.mark.parametrize(("cell", "message"), [("", "empty cell"), ("abc", "'abc' is not a number")])
def test_bad_cell_named_by_line_and_column(tmp_path, cell, message):
    write_poses(tmp_path / "poses.csv", track(["a", "b"], ["head"]))
    p = tmp_path / "poses.csv"
    lines = p.read_text().splitlines()
    cells = lines[3].split(",")
    cells[3] = cell  # column 'b' of frame 2, line 4
    lines[3] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ClipError, match=rf"poses.csv: line 4, column 'b': {message}"):
        read_poses(tmp_path)


def test_duplicate_frames_refused_and_order_restored(tmp_path):
    tr = track(["a"], ["head"])
    write_poses(tmp_path / "poses.csv", tr)
    p = tmp_path / "poses.csv"
    header, *rows = p.read_text().splitlines()
    p.write_text("\n".join([header, *rows, rows[2]]) + "\n")
    with pytest.raises(ClipError, match=r"frame 2 appears twice \(lines 4 and 8\)"):
        read_poses(tmp_path)
    p.write_text("\n".join([header, *rows[::-1]]) + "\n")
    with pytest.warns(HumimWarning, match=r"not in frame order \(line 3: frame 4 after frame 5\): sorted by frame"):
        same(read_poses(tmp_path), tr)
    p.write_text("\n".join([header, rows[0].replace("0,", "1.5,", 1)]) + "\n")
    with pytest.raises(ClipError, match=r"line 2, column 'frame': '1.5' is not a frame index"):
        read_poses(tmp_path)


def test_semicolon_file_is_named(tmp_path: Path):
    (tmp_path / "poses.csv").write_text("frame;time;a\n0;0;1\n")
    with pytest.raises(ClipError, match="separated by commas"):
        read_poses(tmp_path)


def test_drop_implausible_values(upper_body):
    """Outside the URDF limits by more than the tolerance, non-finite, or beyond +-ABSURD: set to NaN and
    counted per joint in one warning; values within the tolerance and everything else kept as they are."""
    from humim.export import ABSURD, LIMIT_TOLERANCE, drop_implausible

    sk = upper_body
    n = 5
    q = np.tile(sk.rest(), (n, 1))
    kp = np.array([sk.keypoint_positions(x) for x in q])
    tr = PoseTrack(sk.joint_names + ["extra"], list(sk.keypoints), np.arange(n), np.arange(n) / 10.0,
                   np.c_[q, np.zeros(n)], kp)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert drop_implausible(tr, sk) is tr  # nothing to drop: no warning, the same track
    e, w = sk.joint_index("left_elbow_flexion"), sk.joint_index("right_wrist_flexion")
    bad = PoseTrack(tr.joint_names, tr.keypoint_names, tr.frame, tr.time, tr.q.copy(), tr.keypoints.copy())
    bad.q[1, e] = 4.0  # limit 2.62
    bad.q[2, e] = sk.upper[e] + 0.5 * LIMIT_TOLERANCE  # rounding: kept
    bad.q[3, w] = np.inf
    bad.q[4, -1] = 2 * ABSURD  # no limits known: only absurd values go
    bad.keypoints[0, 2, 1] = 1e308
    expected = [r"poses.csv: dropped 3 joint value\(s\) and 1 keypoint position\(s\) that no pose can have, ",
                r"in 4 of 5 frame\(s\).*: left_elbow_flexion 1 outside \[0, 2.62\] \(e.g. 4\); ",
                r"right_wrist_flexion 1 not finite; extra 1 beyond \+-1000 \(e.g. 2000\); ",
                r"1 keypoint position\(s\) not finite or beyond 1000 m \(left_shoulder\)"]
    with pytest.warns(HumimWarning, match="".join(expected)):
        got = drop_implausible(bad, sk)
    dropped = ~np.isfinite(got.q)
    assert sorted(zip(*np.nonzero(dropped), strict=True)) == [(1, e), (3, w), (4, len(sk.joint_names))]
    assert got.q[2, e] == bad.q[2, e] and np.isnan(got.keypoints[0, 2]).all()
    assert np.isfinite(got.keypoints[0, [0, 1, 3]]).all() and np.isfinite(bad.q[1, e])  # the input untouched


# ------------------------------------------------------------------------------------------ uncertainty columns
def with_trust(tr: PoseTrack) -> PoseTrack:
    n = len(tr)
    flags = [(), ("low_ess",), ("no_person",), (), ("left_hand_lost", "left_depth_motion"), ()][:n]
    sd = np.abs(np.random.default_rng(2).normal(0.1, 0.02, tr.q.shape))
    return PoseTrack(tr.joint_names, tr.keypoint_names, tr.frame, tr.time, tr.q, tr.keypoints, sd, flags)


def test_sd_and_flags_round_trip_and_split_without_names(tmp_path):
    tr = with_trust(track(["a", "cervical_x", "b"], ["head", "pelvis"]))
    write_poses(tmp_path / "poses.csv", tr)
    header = (tmp_path / "poses.csv").read_text().splitlines()[0].split(",")
    assert header == ["frame", "time", "a", "cervical_x", "b", "a_sd", "cervical_x_sd", "b_sd", "head_x", "head_y",
                      "head_z", "pelvis_x", "pelvis_y", "pelvis_z", "flags"]
    got = read_poses(tmp_path)  # no summary.json: split by the header alone
    same(got, tr)
    np.testing.assert_allclose(got.sd, tr.sd, rtol=1e-5)  # 6 significant digits
    assert got.flags == tr.flags
    assert got.flagged("no_person").tolist() == [False, False, True, False, False, False]
    same(read_poses(tmp_path, joint_names=tr.joint_names), tr)
    same(read_poses(tmp_path, keypoint_names=tr.keypoint_names), tr)
    plain = track(["a"], ["head"])
    write_poses(tmp_path / "plain.csv", plain)  # a track without sd keeps the plain layout
    assert read_poses(tmp_path / "plain.csv").sd is None and read_poses(tmp_path / "plain.csv").flags is None


def test_writer_keeps_the_raw_rows_and_replaces_poses_with_the_finished_track(tmp_path):
    from humim.export import PosesWriter

    tr = with_trust(track(["a", "b"], ["head"]))

    def finish(t: PoseTrack) -> PoseTrack:
        return PoseTrack(t.joint_names, t.keypoint_names, t.frame, t.time, t.q + 1.0, t.keypoints, t.sd, t.flags)

    with PosesWriter(tmp_path / "poses.csv", tr.joint_names, tr.keypoint_names, raw=tmp_path / "poses_raw.csv",
                     finish=finish) as w:
        for i in range(len(tr)):
            w.write(int(tr.frame[i]), float(tr.time[i]), tr.q[i], tr.keypoints[i], tr.sd[i], tr.flags[i])
        # while the run goes on, poses.csv holds the rows as tracked, flushed one by one
        assert len(read_poses(tmp_path / "poses.csv")) == len(tr)
    np.testing.assert_allclose(read_poses(tmp_path / "poses_raw.csv").q, tr.q, rtol=1e-8)
    done = read_poses(tmp_path / "poses.csv")
    np.testing.assert_allclose(done.q, tr.q + 1.0, rtol=1e-8)
    assert done.flags == tr.flags

    def broken(t: PoseTrack) -> PoseTrack:
        raise ValueError("no")

    with pytest.warns(HumimWarning, match="left as tracked, not smoothed"):
        with PosesWriter(tmp_path / "p2.csv", tr.joint_names, tr.keypoint_names, finish=broken) as w:
            w.write(0, 0.0, tr.q[0], tr.keypoints[0], tr.sd[0], ())
    np.testing.assert_allclose(read_poses(tmp_path / "p2.csv").q, tr.q[:1], rtol=1e-8)
    with pytest.raises(ValueError, match="flags"):
        PosesWriter(tmp_path / "p3.csv", ["a"], [], uncertainty=True).write(0, 0.0, [0.0], np.zeros((0, 3)),
                                                                            None, ("a;b",))


def test_hidden_frames_are_not_implausible(tmp_path):
    from humim.export import drop_implausible

    tr = with_trust(track(["a", "b"], ["head"]))
    q, kp = tr.q.copy(), tr.keypoints.copy()
    q[2], kp[2] = np.nan, np.nan  # the no_person frame holds NaN by design
    hidden = PoseTrack(tr.joint_names, tr.keypoint_names, tr.frame, tr.time, q, kp, tr.sd, tr.flags)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert drop_implausible(hidden) is hidden
    q[3, 0] = np.nan  # a NaN elsewhere is still said
    with pytest.warns(HumimWarning, match="dropped 1 joint value"):
        drop_implausible(PoseTrack(tr.joint_names, tr.keypoint_names, tr.frame, tr.time, q, kp, tr.sd, tr.flags))
