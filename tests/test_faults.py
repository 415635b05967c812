"""Fault suite (issue #20): what an attacker and a careless user did to humim, and what it must answer.

Every case ends in exit 1 with one line, or exit 0 with one-line warnings, and never leaves a result
folder that says more than is true: the probe's findings (re-run then crash, two runs into one folder,
impossible values in clinical output, exports of damaged files, implausible cameras, a result without
summary.json), a generated fuzz of scene.json / init.json fields and poses.csv cells, kill -9 of real
``humim track`` runs at random points, and concurrent runs into one folder. Small clips (160x120, 15
frames, 5 particles) keep the whole file under a minute.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from helpers import finished
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from humim.cli import main
from humim.exceptions import HumimError, HumimWarning
from humim.export import POSES_CSV, SUMMARY_JSON, read_poses, read_summary, write_json, write_poses
from humim.formats import read_angles_csv
from humim.pipeline import track_clip
from humim.report import analyze
from humim.results import incomplete_path, previous_path, result_status, running_holder, staging_path
from humim.skeleton import Skeleton
from humim.synth import SynthSettings, make_clip
from humim.trackers import InitRefinement, TrackerSettings

pytestmark = pytest.mark.slow

FRAMES = 15
TRACK_ARGS = ["--particles", "5", "--no-refine-init", "--no-detect"]
SETTINGS = TrackerSettings(n_particles=5, init_refinement=InitRefinement(iterations=0))
#: track_clip's keyword arguments of the runs here: no 2-D detector (it would take most of the time)
FAST = {"settings": SETTINGS, "progress": False, "detections": False}
#: Lines a command may print to stderr besides its warnings and its one error: progress and "wrote X".
INFO = re.compile(r"^(\s+frame \d+/\d+|\s+initial pose|\s+detect(ing 2-D keypoints|: \d+/)|wrote |tracked )")


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("faults")


@pytest.fixture(scope="module")
def clip(root: Path) -> Path:
    return make_clip(root / "clip", SynthSettings(seconds=1.0, width=160, height=120), progress=False)


@pytest.fixture(scope="module")
def result(clip: Path, root: Path) -> Path:
    """A complete result of the clip (seed 0), to copy and damage."""
    track_clip(clip, root / "result", **FAST)
    return root / "result"


def copy_of(folder: Path, dest: Path) -> Path:
    shutil.copytree(folder, dest)
    return dest


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, list[str], list[str]]:
    """``humim *argv`` in this process: (exit code, error lines, warning lines). Fails on a traceback
    (an exception main() does not turn into one line), on any other stderr line, and unless the
    outcome is exit 1 with exactly one error line or exit 0 with none."""
    rc = main(list(argv))
    err = capsys.readouterr().err
    cmd = argv[0]
    lines = [ln for ln in re.split(r"[\r\n]+", err) if ln.strip()]
    errors = [ln for ln in lines if ln.startswith(f"humim {cmd}: error: ")]
    warns = [ln for ln in lines if ln.startswith(f"humim {cmd}: warning: ")]
    other = [ln for ln in lines if ln not in errors and ln not in warns and not INFO.match(ln)]
    assert not other, f"humim {' '.join(argv)}: unexpected stderr {other}"
    assert (rc, len(errors)) in ((0, 0), (1, 1)), f"humim {' '.join(argv)}: exit {rc}, stderr {lines}"
    return rc, errors, warns


def edit_cells(poses: Path, edits: list[tuple[int, int, str]]) -> None:
    """Set poses.csv cells (data row, column) to the given texts."""
    with poses.open(newline="") as f:
        rows = list(csv.reader(f))
    for r, c, text in edits:
        rows[1 + r][c] = text
    with poses.open("w", newline="") as f:
        csv.writer(f).writerows(rows)


def column(poses: Path, name: str) -> int:
    return poses.read_text().splitlines()[0].split(",").index(name)


# ---------------------------------------------------------------------------------------------- the probe's cases
def test_result_without_summary_or_incomplete_is_said(result: Path, clip: Path, tmp_path: Path, capsys):
    """#10: poses.csv without summary.json (kill -9 of an older humim, a copied file) is not 'finished'."""
    r = copy_of(result, tmp_path / "r")
    (r / SUMMARY_JSON).unlink()
    files = sorted(p.name for p in r.iterdir())
    for cmd in (["eval", str(r), str(clip)], ["report", str(r)], ["export", str(r)]):
        rc, errors, _ = run_cli(capsys, *cmd)
        assert rc == 1 and "has no summary.json: not a finished humim result" in errors[0]
        assert f"{FRAMES} frame(s) of an unknown total; --allow-incomplete uses it anyway" in errors[0]
    assert sorted(p.name for p in r.iterdir()) == files  # nothing derived from it
    rc, _, warns = run_cli(capsys, "eval", str(r), str(clip), "--allow-incomplete")
    assert rc == 0 and any(f"{FRAMES} frame(s) of an unknown total; used anyway" in w for w in warns)
    # a run that stopped at frame 8 of 15
    s = read_summary(result)
    write_json(r / SUMMARY_JSON, {**s, "complete": False, "frames_done": 8, "error": "KeyboardInterrupt: "})
    edit = (r / POSES_CSV).read_text().splitlines()[:9]
    (r / POSES_CSV).write_text("\n".join(edit) + "\n")
    rc, errors, _ = run_cli(capsys, "export", str(r), "--format", "trc")
    assert rc == 1 and "is incomplete (KeyboardInterrupt: ): 8 frame(s) of 15" in errors[0]
    rc, _, warns = run_cli(capsys, "export", str(r), "--format", "trc", "--allow-incomplete")
    assert rc == 0 and (r / "markers.trc").is_file() and any("8 frame(s) of 15" in w for w in warns)


def test_impossible_joint_values_do_not_reach_clinical_output(tmp_path: Path, capsys):
    """#5: an elbow at 4.0 rad (limit 2.62) made a 188.7 deg range; 1e308 moved a repetition. Now both
    cells are dropped (one warning naming the joints) and the summary is the unedited one's."""
    from test_report import flexion_exercise

    sk = Skeleton.default()
    tr = flexion_exercise(sk)
    clean, bad = tmp_path / "clean", tmp_path / "bad"
    for d in (clean, bad):
        write_poses(d / POSES_CSV, tr)
        write_json(d / SUMMARY_JSON, finished(len(tr), fps_video=20.0))
    elbow, shoulder = column(bad / POSES_CSV, "left_elbow_flexion"), column(bad / POSES_CSV, "right_shoulder_flexion")
    edit_cells(bad / POSES_CSV, [(30, elbow, "4.0"), (12, shoulder, "1e308"), (50, 1, "1e308")])
    ref = analyze(clean)
    with pytest.warns(HumimWarning) as caught:
        an = analyze(bad)
    text = " | ".join(str(w.message) for w in caught)
    assert "left_elbow_flexion 1 outside [0, 2.62] (e.g. 4)" in text and "right_shoulder_flexion 1 outside" in text
    assert "1 time cell(s) not finite or absurd (e.g. frame 50: 1e+308 s)" in text
    for name in ("left_elbow_flexion", "right_shoulder_flexion", "left_shoulder_flexion"):
        a, b = ref.session.angles[name], an.session.angles[name]
        assert abs(a.range - b.range) < 1.0, name  # deg: one frame of 141 interpolated
        assert [(r.start_frame, r.peak_frame, r.end_frame) for r in a.repetitions] == \
            [(r.start_frame, r.peak_frame, r.end_frame) for r in b.repetitions], name
    assert any("dropped 2 joint value(s)" in n for n in an.notes)  # shown in the report too
    rc, _, warns = run_cli(capsys, "report", str(bad))
    assert rc == 0 and any("dropped 2 joint value(s)" in w for w in warns)
    clinical = json.loads((bad / "clinical.json").read_text())
    assert clinical["angles"]["left_elbow_flexion"]["range"] < 1.0  # held at 30 deg (was 188.7)


def test_export_writes_what_it_can_and_nothing_for_no_rows(result: Path, tmp_path: Path, capsys):
    """#7: one NaN cell made a LinAlgError traceback and no motion.bvh; a header-only poses.csv a
    ValueError and half-written files."""
    r = copy_of(result, tmp_path / "r")
    edit_cells(r / POSES_CSV, [(5, column(r / POSES_CSV, "left_clavicle_elevation"), "nan"),
                               (9, column(r / POSES_CSV, "head_x"), "inf")])
    rc, _, warns = run_cli(capsys, "export", str(r), "--format", "all")
    assert rc == 0 and {"angles.csv", "markers.trc", "motion.bvh"} <= {p.name for p in r.iterdir()}
    assert any("dropped 1 joint value(s) and 1 keypoint position(s)" in w for w in warns)
    assert any("motion.bvh: 1 missing joint value(s) in 1 of 15 frame(s) interpolated" in w for w in warns)
    assert any("markers.trc: 1 marker position(s) missing in 1 frame(s), left as empty cells" in w for w in warns)
    frames, angles = read_angles_csv(r / "angles.csv")
    assert len(frames) == FRAMES and np.isfinite(angles.values[[0, 4, 6, 14]]).any()
    motion = (r / "motion.bvh").read_text().split("MOTION\n")[1].splitlines()[2:]
    assert len(motion) == FRAMES and all(math.isfinite(float(v)) for ln in motion for v in ln.split())
    # header only: one line, and no file written
    h = tmp_path / "h"
    h.mkdir()
    (h / POSES_CSV).write_text((r / POSES_CSV).read_text().splitlines()[0] + "\n")
    write_json(h / SUMMARY_JSON, finished(0))
    rc, errors, _ = run_cli(capsys, "export", str(h), "--format", "all")
    assert rc == 1 and "poses.csv: a header but no rows" in errors[0]
    assert sorted(p.name for p in h.iterdir()) == [POSES_CSV, SUMMARY_JSON]


def test_damaged_poses_files_are_one_line(result: Path, tmp_path: Path, capsys):
    """#4's NUL bytes (two writers into one file), a frame index past any clip: one line each."""
    r = copy_of(result, tmp_path / "r")
    data = (r / POSES_CSV).read_bytes()
    at = data.index(b"\n", data.index(b"\n") + 1) + 1  # after the header and the first row
    (r / POSES_CSV).write_bytes(data[:at] + b"\0" * 2000 + data[at:])
    rc, errors, _ = run_cli(capsys, "export", str(r), "--allow-incomplete")
    assert rc == 1 and "poses.csv: line 3" in errors[0]
    (r / POSES_CSV).write_bytes(data)
    edit_cells(r / POSES_CSV, [(3, 0, "1e300")])
    rc, errors, _ = run_cli(capsys, "export", str(r))
    assert rc == 1 and "column 'frame': '1e300' is not a frame index" in errors[0]


@pytest.mark.parametrize(("field", "value", "message"), [
    ("K", "1e308", r"camera field 'K': horizontal field of view 9.\d+e-305 deg for a 160x120 image"),
    ("dist", [1e6, 0, 0, 0, 0], r"camera field 'dist' \[1000000.0, 0.0, 0.0, 0.0, 0.0\] scales the image corners "
                                r"by 80.\d"),
    ("dist", [-2, 0, 0, 0, 0], r"camera field 'dist' .* folds back inside the image"),
])
def test_implausible_camera_is_refused_at_load(clip: Path, tmp_path: Path, capsys, field, value, message):
    """#9: K[0][0] = 1e308 failed later as 'all 25 particles have zero likelihood', naming neither
    scene.json nor K; dist = [1e6, 0, 0, 0, 0] tracked to exit 0."""
    c = copy_of(clip, tmp_path / "c")
    scene = json.loads((c / "scene.json").read_text())
    if field == "K":
        scene["camera"]["K"][0][0] = float(value)
    else:
        scene["camera"][field] = value
    (c / "scene.json").write_text(json.dumps(scene))
    rc, errors, _ = run_cli(capsys, "track", str(c), "--out", str(tmp_path / "out"), *TRACK_ARGS)
    assert rc == 1 and re.search(rf"{c}/scene.json: 'camera': {message}", errors[0]), errors
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------- fuzz: clip inputs
SPECIAL = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-300, 0, -1, 0.5, 3, True, False, None, "x", "",
           [], {}, [1, 2], [[1.0]], [math.nan] * 3, {"a": 1}, "NaN", 10**30]
DELETE = object()


def _paths(value: object, prefix: tuple = ()) -> list[tuple]:
    """Every path into a JSON value (containers and leaves)."""
    out = [prefix] if prefix else []
    if isinstance(value, dict):
        for k, v in value.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += _paths(v, (*prefix, i))
    return out


def _set(doc: dict, path: tuple, value: object) -> None:
    """doc at path = value (DELETE: removed); nothing when an earlier edit replaced a container on the way."""
    node = doc
    for k in path[:-1]:
        inside = isinstance(node, dict) and k in node or isinstance(node, list) and isinstance(k, int) and k < len(node)
        if not inside:
            return
        node = node[k]
    if not isinstance(node, dict | list):
        return
    if value is DELETE:
        if isinstance(node, dict):
            node.pop(path[-1], None)
        else:
            node[path[-1]] = None
    elif isinstance(node, dict) or path[-1] < len(node):
        node[path[-1]] = value


@pytest.fixture(scope="module")
def clip_files(clip: Path) -> tuple[dict, dict, list[tuple]]:
    scene, init = (json.loads((clip / n).read_text()) for n in ("scene.json", "init.json"))
    paths = [("scene.json", *p) for p in _paths(scene)] + [("init.json", *p) for p in _paths(init)]
    paths += [("scene.json", k) for k in ("urdf", "locked_joints", "keypoints", "root", "cameras")]
    paths += [("scene.json", "camera", "dist"), ("init.json", "joints", "no_such_joint")]
    return scene, init, paths


def _track_edited(clip: Path, capsys: pytest.CaptureFixture[str], docs: dict[str, dict]) -> None:
    """humim track (1 frame) of the clip with scene.json / init.json replaced by ``docs``: exit 1 with one
    line, or 0 with warnings and a complete result."""
    with tempfile.TemporaryDirectory(dir=clip.parent) as tmp:
        c = Path(tmp) / "clip"
        c.mkdir()
        for name in ("video.mp4", "background.png", "truth.npz"):
            (c / name).symlink_to(clip / name)
        for name, doc in docs.items():
            (c / name).write_text(json.dumps(doc))  # NaN / Infinity written as JSON's common extension
        out = Path(tmp) / "out"
        rc, _, _ = run_cli(capsys, "track", str(c), "--out", str(out), "--max-frames", "1", *TRACK_ARGS)
        if rc == 0:
            assert result_status(out).complete
        elif (out / POSES_CSV).exists():
            assert not result_status(out).complete
        elif (out / SUMMARY_JSON).exists():  # stopped while setting up, after the folder was locked
            with pytest.raises(HumimError, match="the run stopped before its first frame"):
                result_status(out)


def test_every_field_of_scene_and_init_once(clip: Path, clip_files, capsys):
    """Each field of scene.json and init.json (and absent optional ones) set to one bad value or removed,
    the values taken in turn: NaN, inf, huge, wrong types, ..."""
    scene0, init0, paths = clip_files
    values = [*SPECIAL, DELETE]
    for i, path in enumerate(paths):
        docs = {"scene.json": copy.deepcopy(scene0), "init.json": copy.deepcopy(init0)}
        _set(docs[path[0]], path[1:], values[i % len(values)])
        _track_edited(clip, capsys, docs)


@settings(max_examples=int(os.environ.get("HUMIM_FUZZ_EXAMPLES", "20")), deadline=None,
          derandomize="HUMIM_FUZZ_EXAMPLES" not in os.environ, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_fuzz_scene_and_init(clip: Path, clip_files, capsys, data):
    """NaN / inf / huge / wrong types / missing in up to three fields of scene.json or init.json at once,
    generated by hypothesis (HUMIM_FUZZ_EXAMPLES=500 for a longer, random search)."""
    scene0, init0, paths = clip_files
    docs = {"scene.json": copy.deepcopy(scene0), "init.json": copy.deepcopy(init0)}
    values = st.one_of(st.sampled_from(SPECIAL), st.just(DELETE), st.floats(allow_nan=True, allow_infinity=True),
                       st.integers(-10**20, 10**20), st.text(max_size=4))
    for path, value in data.draw(st.lists(st.tuples(st.sampled_from(paths), values), min_size=1, max_size=3)):
        _set(docs[path[0]], path[1:], value)
    _track_edited(clip, capsys, docs)


# ---------------------------------------------------------------------------------------------- fuzz: poses.csv
CELLS = ["nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e400", "4.0", "-50", "1e5", "", " ", "abc", "0x1F",
         "1e", "--1", "\0", "1e300", "-0", "3.14"]


@settings(max_examples=int(os.environ.get("HUMIM_FUZZ_EXAMPLES", "25")), deadline=None,
          derandomize="HUMIM_FUZZ_EXAMPLES" not in os.environ, suppress_health_check=list(HealthCheck))
@given(edits=st.lists(st.tuples(st.integers(0, FRAMES - 1), st.integers(0, 2 + 24 + 33 - 1),
                                st.one_of(st.sampled_from(CELLS), st.floats().map(repr))), min_size=1, max_size=4))
def test_fuzz_poses_cells(result: Path, clip: Path, capsys, edits):
    """Damaged poses.csv cells: export (all formats) and eval exit 1 with one line or 0 with warnings;
    what they write holds finite numbers or empty cells, and the clinical summary has no impossible range."""
    with tempfile.TemporaryDirectory(dir=result.parent) as tmp:
        r = copy_of(result, Path(tmp) / "r")
        edit_cells(r / POSES_CSV, edits)
        rc, _, _ = run_cli(capsys, "export", str(r), "--format", "all")
        if rc == 0:
            for name in ("angles.csv", "markers.trc"):
                cells = re.split(r"[\t,\n]", (r / name).read_text().split("\n", 6 if name.endswith("trc") else 1)[-1])
                assert all(not c or math.isfinite(float(c)) for c in cells), name
            if (r / "motion.bvh").is_file():
                motion = (r / "motion.bvh").read_text().split("MOTION\n")[1].splitlines()[2:]
                assert all(math.isfinite(float(v)) for ln in motion for v in ln.split())
        run_cli(capsys, "eval", str(r), str(clip))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                an = analyze(r)
        except HumimError:
            return
        for name, s in an.session.angles.items():
            assert not math.isfinite(s.range) or 0 <= s.range <= 360, (name, s.range)


# ---------------------------------------------------------------------------------------------- kill -9, concurrency
def _humim(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "humim", *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)


def _until(cond, proc: subprocess.Popen, timeout: float = 90.0) -> None:
    """Wait until cond() or the process ends."""
    t0 = time.monotonic()
    while not cond() and proc.poll() is None and time.monotonic() - t0 < timeout:
        time.sleep(0.01)


def _rows(folder: Path) -> int:
    p = folder / POSES_CSV
    return max(0, p.read_bytes().count(b"\n") - 1) if p.is_file() else -1


def test_kill_9_at_random_points_leaves_a_true_folder(clip: Path, result: Path, tmp_path: Path):
    """#3, #10: runs killed (SIGKILL) at random points, re-runs over a complete result and into a fresh
    --out, all at once: each folder holds the earlier complete result or a consistent partial one, the
    readers say which, and the next run settles what the killed one left."""
    rng = np.random.default_rng(20)
    earlier = (result / POSES_CSV).read_bytes()
    cases, kills = [], []
    for i, (when, rerun) in enumerate((("any", True), ("rows", True), ("rows", False), ("any", False))):
        out = tmp_path / f"r{i}"
        if rerun:
            copy_of(result, out)  # a complete result of seed 0; the re-run uses seed 1 (other poses)
        proc = _humim("track", str(clip), "--out", str(out), *TRACK_ARGS, "--seed", "1")
        cases.append((out, proc, when, rerun))
        writing = staging_path(out) if rerun else out
        if when == "any":  # a moment of start-up, validation or tracking
            at = time.monotonic() + float(rng.uniform(0.5, 5.0))
            kills.append((proc, lambda at=at: time.monotonic() >= at))
        else:  # in the middle of tracking, after k rows
            k = int(rng.integers(1, FRAMES))
            kills.append((proc, lambda w=writing, k=k: _rows(w) >= k))
    t0 = time.monotonic()
    while kills and time.monotonic() - t0 < 120:
        for proc, due in list(kills):
            if proc.poll() is not None or due():
                proc.send_signal(signal.SIGKILL)
                kills.remove((proc, due))
        time.sleep(0.01)
    for out, proc, when, rerun in cases:
        proc.wait(60)
        what = f"{out.name} ({when}, {'re-run' if rerun else 'fresh'}, exit {proc.returncode})"
        st = result_status(out) if (out / POSES_CSV).is_file() else None
        if rerun:  # the earlier complete result, or (killed after the swap) the new complete one
            assert st is not None and st.complete, (what, st)
            if (out / POSES_CSV).read_bytes() != earlier:
                assert st.rows == FRAMES and proc.returncode == 0, what
        elif st is not None and not st.complete:  # a consistent partial one, that says so
            assert f"stopped without finishing (killed?); {st.rows} frame(s) of {FRAMES}" in st.problem, (what, st)
        if when == "rows":
            assert proc.returncode == -signal.SIGKILL, what  # killed mid-run indeed
            assert rerun or (st is not None and 1 <= st.rows <= FRAMES), (what, st)
        assert not previous_path(out).exists(), what
    for out, _, _, rerun in cases:  # the next run settles it and the folder is true again
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", HumimWarning)
            track_clip(clip, out, max_frames=3, **FAST)
        assert result_status(out).complete and result_status(out).rows == 3
        assert not staging_path(out).exists() and not previous_path(out).exists()
        if incomplete_path(out).exists():  # a killed re-run's frames, kept beside and said to be partial
            assert rerun and any("the partial result of a run that was stopped" in str(w.message) for w in caught)
            assert "stopped without finishing" in result_status(incomplete_path(out)).problem


def test_two_runs_into_one_folder_never_both_succeed(clip: Path, tmp_path: Path, capsys):
    """#4: two runs into one folder both reported success, leaving NUL bytes and mixed files. The second
    is refused with one line naming the folder and the first run's pid; the first completes."""
    out = tmp_path / "r"
    first = _humim("track", str(clip), "--out", str(out), "--particles", "30", "--no-refine-init", "--no-detect")
    _until(lambda: running_holder(out) is not None, first)
    assert first.poll() is None, first.stderr.read() if first.stderr else ""
    rc, errors, _ = run_cli(capsys, "track", str(clip), "--out", str(out), *TRACK_ARGS)
    assert rc == 1 and re.search(rf"{out}: another humim run \(pid {first.pid} on .*\) is writing this result "
                                 "folder", errors[0]), errors
    assert first.wait(120) == 0
    st = result_status(out)
    assert st.complete and st.rows == FRAMES
    assert read_summary(out)["settings"]["n_particles"] == 30  # the first run's, whole
    assert len(read_poses(out)) == FRAMES and b"\0" not in (out / POSES_CSV).read_bytes()
