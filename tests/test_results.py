"""The result folder (humim.results): staging, the lock, what a killed run leaves, completeness checks.

These tests run the folder protocol without tracking (rows written by hand), so every intermediate
state a kill -9 can leave is built exactly; tests/test_faults.py kills real ``humim track`` runs.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from humim.exceptions import ClipError, HumimWarning, IncompleteResult, ResultBusy
from humim.export import POSES_CSV, SUMMARY_JSON, PosesWriter, read_poses, read_summary, write_json
from humim.results import (
    ResultFolder,
    check_result,
    count_rows,
    incomplete_path,
    lock_path,
    previous_path,
    result_status,
    running_holder,
    staging_path,
)

JOINTS, KEYPOINTS = ["a", "b"], ["head"]


def run(out: Path, n: int, total: int | None = None, value: float = 0.0, **extra: object) -> Path:
    """A 'tracking run' of n of ``total`` frames (joint a = value) through ResultFolder, closed normally."""
    total = n if total is None else total
    rf = ResultFolder(out)
    with PosesWriter(rf.path / POSES_CSV, JOINTS, KEYPOINTS) as w:
        for i in range(n):
            w.write(i, i / 10, [value, i], np.zeros((1, 3)))
    return rf.close({"complete": n == total, "frames_done": n, "frames_total": total, **extra})


def frames_and_value(folder: Path) -> tuple[int, float]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HumimWarning)
        tr = read_poses(folder)
    return len(tr), float(tr.q[0, 0])


def leftovers(out: Path) -> list[str]:
    """Hidden staging / previous folders humim left beside ``out``."""
    return sorted(p.name for p in (staging_path(out), previous_path(out)) if p.exists())


def test_fresh_folder_says_running_first_then_the_truth(tmp_path):
    out = tmp_path / "r"
    rf = ResultFolder(out)
    assert rf.path == out and not rf.replacing
    s = read_summary(out)
    assert s["complete"] is False and s["running"]["pid"] == os.getpid()  # before any row
    with pytest.raises(IncompleteResult, match="is being written by a humim run .pid"):
        check_result(out)
    with PosesWriter(out / POSES_CSV, JOINTS, KEYPOINTS) as w:
        w.write(0, 0.0, [0, 0], np.zeros((1, 3)))
        st = result_status(out)
        assert not st.complete and st.rows == 1
        assert "still being written" in st.problem and f"pid {os.getpid()}" in st.problem
    rf.close({"complete": True, "frames_done": 1, "frames_total": 1})
    assert check_result(out).complete and running_holder(out) is None
    assert sorted(p.name for p in tmp_path.iterdir()) == [lock_path(out).name, "r"]


def test_rerun_keeps_the_earlier_result_until_it_is_complete(tmp_path):
    out = tmp_path / "r"
    run(out, 5, value=1.0)
    (out / "metrics.json").write_text("{}")
    (out / "notes.txt").write_text("mine")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    rf = ResultFolder(out)
    assert rf.replacing and rf.path == staging_path(out)
    with PosesWriter(rf.path / POSES_CSV, JOINTS, KEYPOINTS) as w:
        for i in range(7):
            w.write(i, i / 10, [2.0, i], np.zeros((1, 3)))
            assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # untouched while the run goes on
    with pytest.warns(HumimWarning, match=r"replaced the earlier result; removed its metrics.json"):
        assert rf.close({"complete": True, "frames_done": 7, "frames_total": 7}) == out
    assert frames_and_value(out) == (7, 2.0) and check_result(out).complete
    assert (out / "notes.txt").read_text() == "mine" and not (out / "metrics.json").exists()
    assert leftovers(out) == []


def test_rerun_that_stops_keeps_a_complete_result_and_sets_its_frames_aside(tmp_path):
    out = tmp_path / "r"
    run(out, 5, value=1.0)
    with pytest.warns(HumimWarning, match=r"kept the earlier complete result; this run's partial result \(3 of 9 "
                                          r"frames\) is in .*r\.incomplete"):
        where = run(out, 3, total=9, value=2.0, error="KeyboardInterrupt: ")
    assert where == incomplete_path(out)
    assert frames_and_value(out) == (5, 1.0) and check_result(out).complete
    assert frames_and_value(where) == (3, 2.0)
    with pytest.raises(IncompleteResult, match=r"r.incomplete is incomplete \(KeyboardInterrupt: \): 3 frame\(s\) "
                                               r"of 9; --allow-incomplete"):
        check_result(where)
    # an earlier incomplete result is not worth keeping: the newer one (complete or not) replaces it
    assert run(incomplete_path(out), 4, total=9, value=3.0) == incomplete_path(out)
    assert frames_and_value(incomplete_path(out)) == (4, 3.0)
    assert leftovers(out) == [] and leftovers(incomplete_path(out)) == []


def test_a_second_run_is_refused_naming_the_folder_and_the_pid(tmp_path):
    out = tmp_path / "r"
    rf = ResultFolder(out)
    with pytest.raises(ResultBusy, match=rf"{out}: another humim run \(pid {os.getpid()} on .*\) is writing"):
        ResultFolder(out)
    rf.close()
    ResultFolder(out).close()  # free again


def test_the_lock_dies_with_its_process(tmp_path):
    """kill -9 of a run holding the lock: the kernel releases it, no stale lock refuses the next run."""
    out = tmp_path / "r"
    code = (f"import os, signal\nfrom humim.results import ResultFolder\nrf = ResultFolder({str(out)!r})\n"
            "print('locked', flush=True)\nos.kill(os.getpid(), signal.SIGKILL)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == -9 and "locked" in r.stdout
    assert running_holder(out) is None
    with pytest.raises(IncompleteResult, match="stopped before its first frame: no poses.csv yet"):
        check_result(out)
    run(out, 2)
    assert check_result(out).complete


def test_what_a_killed_run_leaves_is_settled_by_the_next(tmp_path):
    """Each state a kill -9 can leave, built by hand: the next run finds a true folder."""
    out = tmp_path / "r"

    def killed_staging(n: int, complete: bool) -> None:  # a re-run killed before its result was moved
        st = staging_path(out)
        st.mkdir()
        with PosesWriter(st / POSES_CSV, JOINTS, KEYPOINTS) as w:
            for i in range(n):
                w.write(i, i / 10, [9.0, i], np.zeros((1, 3)))
        write_json(st / SUMMARY_JSON, {"complete": True, "frames_done": n, "frames_total": n} if complete
                   else {"complete": False, "running": {"pid": 1}})

    # 1. killed while tracking: the earlier complete result stays, the partial one is set aside
    run(out, 5, value=1.0)
    killed_staging(2, complete=False)
    with pytest.warns(HumimWarning, match=r"the partial result of a run that was stopped \(2 of an unknown "):
        ResultFolder(out).close()
    assert frames_and_value(out) == (5, 1.0) and frames_and_value(incomplete_path(out)) == (2, 9.0)
    # 2. killed between the two renames of a complete run: it is moved into place
    killed_staging(6, complete=True)
    out.rename(previous_path(out))
    ResultFolder(out).close()
    assert frames_and_value(out) == (6, 9.0) and check_result(out).complete and leftovers(out) == []
    # 3. the same with a partial run: the earlier result is put back
    killed_staging(2, complete=False)
    out.rename(previous_path(out))
    with pytest.warns(HumimWarning) as caught:
        ResultFolder(out).close()
    assert "put the earlier result back" in str(caught[0].message) and "r.incomplete" in str(caught[1].message)
    assert frames_and_value(out) == (6, 9.0) and check_result(out).complete
    # 4. killed while the earlier result was being cleared away: its foreign files join the new one
    shutil.copytree(out, previous_path(out))
    (previous_path(out) / "notes.txt").write_text("mine")
    ResultFolder(out).close()
    assert (out / "notes.txt").read_text() == "mine" and leftovers(out) == []
    # a reader in state 2/3 (no folder) is told where the earlier result is
    out.rename(previous_path(out))
    with pytest.raises(ClipError, match=r"stopped while replacing it; the earlier result is in .*\.r\.humim-previous"):
        check_result(out)


def test_check_result_says_what_is_wrong(tmp_path):
    out = tmp_path / "r"
    run(out, 4)
    assert check_result(out).rows == 4
    (out / SUMMARY_JSON).unlink()
    with pytest.raises(IncompleteResult, match=r"has no summary.json: not a finished humim result.*4 frame\(s\) of an "
                                               r"unknown total; --allow-incomplete uses it anyway"):
        check_result(out)
    with pytest.warns(HumimWarning, match=r"has no summary.json.*4 frame\(s\).*used anyway \(--allow-incomplete\)"):
        assert not check_result(out, allow_incomplete=True).complete
    write_json(out / SUMMARY_JSON, {"complete": True, "frames_done": 6, "frames_total": 6})  # an old summary
    with pytest.raises(IncompleteResult, match=r"says 6 frame\(s\) were tracked but poses.csv has 4 row\(s\)"):
        check_result(out)
    write_json(out / SUMMARY_JSON, {"complete": False, "running": {"pid": 4242, "started": "then"}})
    with pytest.raises(IncompleteResult, match=r"the run that wrote it \(pid 4242, started then\) stopped without "
                                               r"finishing \(killed\?\); 4 frame\(s\) of an unknown total"):
        check_result(out)
    (out / SUMMARY_JSON).write_bytes(b"\0" * 40)
    with pytest.raises(ClipError, match="summary.json: invalid JSON"):
        check_result(out)
    with pytest.raises(ClipError, match="no result: .*nowhere/poses.csv does not exist"):
        check_result(tmp_path / "nowhere")


@pytest.mark.parametrize(("text", "rows"), [
    (b"frame,time,a\n0,0,1\n\n1,0.1,2\n2,0.2", 2),  # a cut-off last line
    (b"frame,time,a\n0,0,1\n1,0.1,2\n2,0.2,", 2),  # cut just after a comma
    (b"frame,time,a\r\n0,0,1\r\n1,0.1,2", 2),  # CRLF, a whole last line without its newline
    (b"frame,time,a\r0,0,1\r1,0.1,2\r", 2),  # CR endings
    (b"frame,time,a\n", 0),
])
def test_count_rows_counts_what_read_poses_reads(tmp_path, text, rows):
    p = tmp_path / POSES_CSV
    p.write_bytes(text)
    assert count_rows(p) == rows
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HumimWarning)
        assert len(read_poses(p)) == rows


def test_out_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ClipError, match="exists and is not a folder"):
        ResultFolder(tmp_path / "f")


def test_initial_summary_is_json(tmp_path):
    rf = ResultFolder(tmp_path / "r")
    assert json.loads((tmp_path / "r" / SUMMARY_JSON).read_text())["complete"] is False
    rf.close()


def test_a_symlinked_folder_is_replaced_where_it_points(tmp_path):
    """--out LINK -> real folder: the re-run replaces the real folder; the link still points to it."""
    real, link = tmp_path / "real", tmp_path / "link"
    run(real, 2, value=1.0)
    link.symlink_to(real)
    run(link, 3, value=2.0)
    assert link.is_symlink() and link.resolve() == real.resolve()
    assert frames_and_value(link) == (3, 2.0) and check_result(real).complete and leftovers(real) == []


def test_a_run_that_fails_while_setting_up_is_closed_at_once(tmp_path):
    """track_clip opens its folder before the (long) set-up: an error there releases the lock and
    settles the folder when the call ends (closes_result_folders), not when the traceback is freed."""
    from humim.results import closes_result_folders

    out = tmp_path / "r"

    @closes_result_folders
    def failing_run() -> None:
        ResultFolder(out, frames_total=9)
        raise ClipError("keyframe 99 is beyond the video's 9 frames")

    with pytest.raises(ClipError) as caught:  # the traceback (and its frames) still referenced here
        failing_run()
    assert running_holder(out) is None
    with pytest.raises(IncompleteResult, match=r"stopped before its first frame \(ClipError: keyframe 99"):
        check_result(out)
    del caught
    run(out, 3)
    assert check_result(out).complete
    rf = ResultFolder(out)  # a re-run failing while setting up leaves the earlier result as it was
    rf.abandon("ClipError: no")
    assert check_result(out).complete and leftovers(out) == []


def test_detections_of_the_earlier_result_are_there_for_the_rerun(tmp_path):
    """reuse=(keypoints2d.npz,): linked into the staging folder, so a re-run finds the detections (and the
    earlier result keeps its copy until it is replaced)."""
    out = tmp_path / "r"
    run(out, 2)
    (out / "keypoints2d.npz").write_bytes(b"detections")
    rf = ResultFolder(out, reuse=("keypoints2d.npz", "absent.npz"))
    assert (rf.path / "keypoints2d.npz").read_bytes() == b"detections"
    assert (out / "keypoints2d.npz").read_bytes() == b"detections"
    with PosesWriter(rf.path / POSES_CSV, JOINTS, KEYPOINTS) as w:
        w.write(0, 0.0, [0, 0], np.zeros((1, 3)))
    rf.close({"complete": True, "frames_done": 1, "frames_total": 1})
    assert (out / "keypoints2d.npz").read_bytes() == b"detections" and leftovers(out) == []
