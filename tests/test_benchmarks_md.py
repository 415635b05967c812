"""docs/benchmarks.md is what scripts/benchmarks_md.py makes of the committed benchmarks/results/*.json.

So a results file that changes without the page (or a page edited by hand) fails here. The rest checks the
script against the files themselves: figures as the JSON has them, tolerance of missing, extra, unknown and
broken files, notes tied to the content they were written for, and one page whatever the hash seed.
"""

from __future__ import annotations

import difflib
import importlib.util
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "benchmarks_md.py"
RESULTS = ROOT / "benchmarks" / "results"
PAGE = ROOT / "docs" / "benchmarks.md"


def _load():
    spec = importlib.util.spec_from_file_location("benchmarks_md", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


bmd = _load()


def _section(page: str, title: str) -> str:
    """The text of the section headed ``## title`` (to the next ``## ``)."""
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", page, flags=re.S | re.M)
    assert m, f"no section {title!r}"
    return m.group(1)


def _row(text: str, first_cell: str) -> list[str]:
    """The cells of the table row whose first cell is ``first_cell``."""
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[0] == first_cell:
            return cells
    raise AssertionError(f"no row {first_cell!r}")


def test_committed_page_is_current() -> None:
    text, _ = bmd.render()
    page = PAGE.read_text(encoding="utf-8")
    if text != page:
        diff = "".join(list(difflib.unified_diff(page.splitlines(True), text.splitlines(True), "docs/benchmarks.md",
                                                 "what the script makes", n=1))[:40])
        pytest.fail("docs/benchmarks.md is stale: run `python scripts/benchmarks_md.py` and commit it\n" + diff)
    assert bmd.main(["--check"]) == 0


def test_every_committed_results_file_has_its_section() -> None:
    """Each file is rendered by its own renderer (no fallback to the generic section), with a link to it."""
    text, warnings = bmd.render()
    assert not [w for w in warnings if "cannot read" in w or "not readable" in w], warnings
    for path in RESULTS.glob("*.json"):
        assert f"(../benchmarks/results/{path.name})" in text
    assert not [w for w in warnings if "its content changed" in w], \
        "a results file changed: drop (or rewrite) its PROVENANCE note in scripts/benchmarks_md.py"


def test_figures_are_the_jsons() -> None:
    """Cells of the tracking and init_robustness tables against the JSON, rounded as the headers say."""
    page, _ = bmd.render()
    data = json.loads((RESULTS / "tracking.json").read_text())
    sec = _section(page, "Tracking: end-effector against full-pose")
    ee25 = next(t for t in data["table"] if t["tracker"] == "end-effector" and t["particles"] == 25
                and t["part_of_clip"] and t["depth_weight"] == 1.0)
    rows = [line for line in sec.splitlines() if line.startswith("| end-effector | 25 | first")]
    assert len(rows) == 1
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    assert cells[3:7] == [f"{ee25['error_mm']:.1f}", f"{ee25['error_px']:.1f}",
                          f"{100 * ee25['tracked_fraction']:.0f} %", f"{1000 * ee25['seconds_per_frame']:.1f}"]
    # the mean rows: the mean over the clips of the per-clip medians, as the benchmark prints them
    data = json.loads((RESULTS / "init_robustness.json").read_text())
    sec = _section(page, "An inexact init.json")
    means = [line for line in sec.splitlines() if line.startswith("| **mean over the clips**")]
    levels = sorted({t["noise"] for t in data["table"]})
    assert len(means) == len(levels)
    for line, noise in zip(means, levels, strict=True):
        refined = statistics.fmean(t["refined_mm"] for t in data["table"] if t["noise"] == noise)
        assert f"**{refined:.1f}**" in line


@pytest.fixture
def results(tmp_path: Path) -> Path:
    out = tmp_path / "results"
    out.mkdir()
    return out


def test_missing_extra_unknown_and_broken_files(results: Path) -> None:
    """Missing fields are dashes, extra fields ignored, unknown and broken files get generic sections and warnings."""
    (results / "tracking.json").write_text(json.dumps({
        "table": [{"tracker": "end-effector", "particles": 25, "frames": 60, "part_of_clip": True, "error_mm": 90.44,
                   "new_field": {"x": 1}}],
        "extra": "ignored"}))
    (results / "widgets.json").write_text(json.dumps({"speed": 12.345, "name": "w", "sizes": [1, 2],
                                                      "rows": [{"a": 1, "b": None}], "deep": {"x": {"y": 1}}}))
    (results / "no_background.json").write_text("{broken")
    (results / "init_robustness.json").write_text(json.dumps([1, 2]))
    (results / "detect.json").write_text(json.dumps({"rows": "not a list"}))
    page, warnings = bmd.render(results, page_dir=results)
    tracking = _section(page, "Tracking: end-effector against full-pose")
    assert _row(tracking, "end-effector")[3:7] == ["90.4", "—", "—", "—"]
    widgets = _section(page, "widgets")
    assert _row(widgets, "`speed`")[1] == "12.3" and _row(widgets, "`sizes`")[1] == "1, 2"
    assert _row(widgets, "1") == ["1", "—"]
    assert "`deep`: object (x), not shown." in widgets
    assert "is not readable JSON" in _section(page, "no background")
    assert "not an object" in _section(page, "init robustness")
    assert "| `rows` | not a list |" in _section(page, "detect")  # its renderer failed: the generic section
    for name in ("widgets.json", "no_background.json", "init_robustness.json", "detect.json"):
        assert any(name in w for w in warnings), (name, warnings)
    assert not any("tracking.json" in w and "changed" not in w for w in warnings)  # it lost its note, no more
    assert "humim bench real" in _section(page, "Benchmarks without a results file")


def test_provenance_note_only_for_its_content(results: Path) -> None:
    """A results file keeps its note (and its staleness mark) while its content is the one the note was written
    for; a re-run with its own record loses the note and shows the record."""
    shutil.copy(RESULTS / "tracking.json", results / "tracking.json")
    page, warnings = bmd.render(results, page_dir=results)
    assert "**Older than later changes.**" in _section(page, "Tracking: end-effector against full-pose")
    assert not warnings
    data = json.loads((RESULTS / "tracking.json").read_text())
    data["table"][0]["error_mm"] += 1.0
    data["measured"] = {"command": "humim bench tracking --seeds 3", "date": "2027-01-02 03:04 UTC",
                        "commit": "abcdef1234", "modified": False, "cpus": 2, "load_average": [1.25, 1.0, 0.5]}
    (results / "tracking.json").write_text(json.dumps(data, indent=1))  # the layout does not matter, the content does
    page, warnings = bmd.render(results, page_dir=results)
    sec = _section(page, "Tracking: end-effector against full-pose")
    assert "Older than" not in sec and "`humim bench tracking --seeds 3`" in sec
    assert "measured 2027-01-02 03:04 UTC at commit `abcdef1234` on 2 CPUs, load average 1.2 / 1.0 / 0.5" in sec
    assert "| `tracking.json` |" in page and "| 2027-01-02 03:04 UTC | not reviewed against the history |" in page
    assert len(warnings) == 1 and "tracking.json" in warnings[0] and "changed" in warnings[0]


def test_check_exit_codes(tmp_path: Path) -> None:
    out = tmp_path / "benchmarks.md"
    assert bmd.main(["--check", "--out", str(out)]) == 1  # no page
    assert bmd.main(["--out", str(out)]) == 0
    assert bmd.main(["--check", "--out", str(out)]) == 0
    out.write_text(out.read_text() + "edited by hand\n")
    assert bmd.main(["--check", "--out", str(out)]) == 1


def test_same_page_whatever_the_hash_seed(tmp_path: Path) -> None:
    """Two processes with different string hashing write the same page (no set or dict order leaks in)."""
    pages = []
    for seed in ("1", "2"):
        out = tmp_path / f"page{seed}.md"
        env = {**os.environ, "PYTHONHASHSEED": seed}
        subprocess.run([sys.executable, str(SCRIPT), "--out", str(out)], check=True, env=env, capture_output=True)
        pages.append(out.read_text())
    assert pages[0] == pages[1] == PAGE.read_text(encoding="utf-8")


def test_run_record() -> None:
    """What a benchmark writes into its results' ``measured``: the command that repeats it, a UTC date, the commit."""
    from benchmarks._common import run_record

    rec = run_record("tracking", ["--seeds", "2", "--clip", "my clip"])
    assert rec["command"] == "humim bench tracking --seeds 2 --clip 'my clip'"
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", rec["date"])
    assert rec["cpus"] == os.cpu_count()
    if shutil.which("git") and (ROOT / ".git").exists():
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout
        assert rec["commit"] and head.startswith(rec["commit"]) and isinstance(rec["modified"], bool)
