"""The README's Python example runs as written (docs as tests)."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs(capsys) -> None:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no Python example"
    for code in blocks:
        exec(compile(code, str(README), "exec"), {})
    out = capsys.readouterr().out
    assert "converged" in out and "True" in out  # status, and the result is within limits


def test_readme_keyframes_example_is_valid(tmp_path: Path) -> None:
    """The README's --keyframes file example reads into joint vectors for the default model."""
    import numpy as np

    from humim.pipeline import read_keyframes
    from humim.skeleton import Skeleton

    blocks = re.findall(r"```json\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no keyframes example"
    path = tmp_path / "keyframes.json"
    path.write_text(blocks[0])
    sk = Skeleton.default()
    keys = read_keyframes(path, sk)
    assert sorted(keys) == [120, 240]
    assert abs(keys[120][sk.joint_index("left_shoulder_flexion")] - 1.9) < 1e-12
    hand = sk.frame_positions(keys[240], [sk.end_effectors["left_hand"]])[0]
    assert np.linalg.norm(hand - [0.45, 0.25, 0.60]) < 0.01  # reachable: solved by IK
