"""benchmarks/model_mismatch.py: what runs without the tracker that fits bodies: its bodies, its clips, the
metrics of one result (here a perfect one, the truth itself, and one off by a known amount) and its tables."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from helpers import load_benchmark

from humim.body import BodyShape
from humim.export import PosesWriter
from humim.io import load_truth
from humim.synth import PRESETS

mm = load_benchmark("model_mismatch")


def test_bodies_are_documented_presets() -> None:
    assert len(mm.BODIES) >= 8 and len(set(mm.BODIES)) == len(mm.BODIES)
    assert set(mm.BODIES) <= set(PRESETS)
    assert {"model", "short", "tall", "slim", "broad", "long_arms", "short_arms", "loose", "ellipsoids"} <= set(
        mm.BODIES)
    assert set(mm.POSTURES) == {"seated", "standing"}
    s = mm.clip_settings("standing", "tall", 1)
    assert s.body == PRESETS["tall"].body and s.appearance == PRESETS["tall"].appearance
    assert mm.clip_settings("seated", "model", 0).body is None


def test_segment_errors_are_relative_to_the_true_lengths() -> None:
    truth = BodyShape(1.1, {"thigh": 0.95})
    fitted = BodyShape(1.1, {"thigh": 0.95 * 1.1, "upper_arm": 1.05})
    errs = mm.segment_errors_pct(fitted, truth, "standing")
    assert errs["thigh"] == pytest.approx(10.0, abs=1e-9) and errs["upper_arm"] == pytest.approx(5.0, abs=1e-9)
    assert errs["shank"] == pytest.approx(0.0, abs=1e-9)
    assert "thigh" not in mm.segment_errors_pct(fitted, truth, "seated")  # the seated model has no legs


def _result(folder: Path, truth, offset: np.ndarray, body: BodyShape | None) -> Path:
    """A result folder reporting the truth's keypoints moved by ``offset`` [m], and summary.json."""
    folder.mkdir()
    with PosesWriter(folder / "poses.csv", truth.joint_names, truth.keypoint_names) as w:
        for i, (q, kp) in enumerate(zip(truth.q, truth.keypoints, strict=True)):
            w.write(i, i / 10.0, q, kp + offset)
    summary = {"seconds_per_frame": 0.1, "joint_names": truth.joint_names, "keypoint_names": truth.keypoint_names}
    if body is not None:
        summary["body"] = body.to_json()
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


@pytest.mark.slow
def test_clip_and_metrics_of_one_run(tmp_path: Path) -> None:
    job = ("standing", "tall", 0, tmp_path / "clip", {"seconds": 0.6, "width": 160, "height": 120})
    made = mm._make(job)
    clip = Path(made["clip"])
    assert BodyShape.load(clip / "truth_body.json") == PRESETS["tall"].body
    truth = load_truth(clip / "truth.npz")
    perfect = mm.run_metrics(_result(tmp_path / "perfect", truth, np.zeros(3), PRESETS["tall"].body), clip,
                             "standing", "fitted")
    assert perfect["error_mm"] == pytest.approx(0.0, abs=1e-3) and perfect["error_px"] < 1e-3
    assert perfect["on_target"] == 1.0 and perfect["root_mm"] == pytest.approx(0.0, abs=1e-3)
    assert perfect["segments_pct"] == pytest.approx(0.0, abs=1e-9)
    off = mm.run_metrics(_result(tmp_path / "off", truth, np.array([0.0, 0.05, 0.0]), BodyShape()), clip,
                         "standing", "fitted")
    assert off["error_mm"] == pytest.approx(50.0, abs=1e-3) and off["root_mm"] == pytest.approx(50.0, abs=1e-3)
    assert off["on_target"] == (1.0 if off["error_px"] < mm.ON_TARGET_PX else 0.0)  # 5 cm sideways, ~14 px here
    tall = PRESETS["tall"].body.scale
    assert off["segments_pct"] == pytest.approx(100 * (1 / tall - 1) * -1, rel=1e-6)  # every segment 1/1.114
    exact = mm.run_metrics(tmp_path / "off", clip, "standing", "exact")
    assert math.isnan(exact["segments_pct"])  # the exact body is given, not fitted


def test_tables_are_medians_over_seeds(tmp_path: Path) -> None:
    rows = [{"posture": "seated", "mode": "exact", "body": b, "seed": s, "error_mm": e, "error_px": 2 * e,
             "on_target": 0.5, "root_mm": math.nan, "segments_pct": math.nan}
            for b, s, e in (("tall", 0, 10.0), ("tall", 1, 30.0), ("tall", 2, 20.0), ("model", 0, 5.0))]
    tabs = mm.tables(rows)
    assert list(tabs) == ["seated, exact"]
    model, tall = tabs["seated, exact"]
    assert (model["body"], tall["body"]) == ("model", "tall")  # in BODIES order
    assert tall["error_mm"] == 20.0 and tall["error_px"] == 40.0 and tall["seeds"] == 3
    assert math.isnan(tall["root_mm"])
    text = mm.format_tables(tabs)
    assert "| tall | 20.0 | 40.0 | 50 % | - | - |" in text and "**seated, exact**" in text
    from humim.export import write_json  # how the benchmark writes its results: NaN as null

    write_json(tmp_path / "tabs.json", tabs)
    assert json.loads((tmp_path / "tabs.json").read_text())["seated, exact"][1]["root_mm"] is None
