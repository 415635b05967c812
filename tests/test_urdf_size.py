"""A URDF too big for memory is refused before Pinocchio builds its data (issue #20 item 2).

References: the memory a Pinocchio ``Data`` really takes (the process's resident set measured
around ``createData``), and the 1000-joint chain of the security probe (200 KB, which took the
viewer's server to 24 GB before).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import psutil
import pytest

from humim.exceptions import ClipError, URDFError
from humim.skeleton import URDF_MAX_BYTES, Skeleton, check_urdf_size, pinocchio_data_bytes

#: The estimate must be within this fraction of the measured resident memory (allocator slack, page rounding).
ESTIMATE_TOL = 0.3


def chain_urdf(path: Path, n: int, joint_type: str = "revolute") -> Path:
    """A serial chain of n joints of one type, each link 0.1 m long."""
    links = "".join(f'<link name="l{i}"/>' for i in range(n + 1))
    limit = '<limit lower="-1" upper="1" effort="1" velocity="1"/>' if joint_type in ("revolute", "prismatic") else ""
    joints = "".join(
        f'<joint name="j{i}" type="{joint_type}"><parent link="l{i}"/><child link="l{i + 1}"/>'
        f'<origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>{limit}</joint>'
        for i in range(n)
    )
    path.write_text(f'<robot name="chain">{links}{joints}</robot>')
    return path


def test_the_probe_chain_is_refused_fast_and_small(tmp_path: Path) -> None:
    urdf = chain_urdf(tmp_path / "chain1000.urdf", 1000)
    assert 150_000 < urdf.stat().st_size < 300_000  # the probe's 200 KB file
    rss0 = psutil.Process().memory_info().rss
    with pytest.raises(URDFError) as e:
        Skeleton.from_urdf(urdf)
    grew = psutil.Process().memory_info().rss - rss0
    msg = str(e.value)
    assert str(urdf) in msg and "1000 degrees of freedom" in msg and "\n" not in msg
    assert grew < 100e6  # refused before the 32 GB data, not after


def test_estimate_matches_pinocchio_memory(tmp_path: Path) -> None:
    """pinocchio_data_bytes(nv) against the resident memory createData() adds for a 110-DoF chain, measured in
    a fresh process (in a long-lived one the allocator reuses memory already counted as resident)."""
    nv = 110
    urdf = chain_urdf(tmp_path / "c.urdf", nv)
    code = (
        "import sys, psutil, pinocchio as pin\n"
        "m = pin.buildModelFromUrdf(sys.argv[1]); p = psutil.Process(); r0 = p.memory_info().rss\n"
        "d = m.createData(); print(m.nv, p.memory_info().rss - r0)\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(urdf)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    got_nv, grew = (int(v) for v in out.stdout.split())
    assert got_nv == nv
    assert abs(pinocchio_data_bytes(nv) - grew) < ESTIMATE_TOL * grew, (pinocchio_data_bytes(nv), grew)


def test_degrees_of_freedom_count_joint_types(tmp_path: Path) -> None:
    assert check_urdf_size(chain_urdf(tmp_path / "a.urdf", 12)) == 12
    assert check_urdf_size(chain_urdf(tmp_path / "b.urdf", 12, "fixed")) == 0
    assert check_urdf_size(chain_urdf(tmp_path / "c.urdf", 5, "floating")) == 30
    assert check_urdf_size(chain_urdf(tmp_path / "d.urdf", 5, "continuous")) == 5


def test_largest_accepted_chain_loads(tmp_path: Path) -> None:
    """The limit named in the refusal is real: that many DoF load, one more is refused."""
    urdf = chain_urdf(tmp_path / "big.urdf", 156)
    with pytest.raises(URDFError, match=r"at most \d+") as e:
        check_urdf_size(urdf)
    found = re.search(r"at most (\d+)", str(e.value))
    assert found is not None
    most = int(found.group(1))
    assert Skeleton.from_urdf(chain_urdf(tmp_path / "ok.urdf", most)).nq == most
    with pytest.raises(URDFError):
        check_urdf_size(chain_urdf(tmp_path / "one_more.urdf", most + 1))
    assert most >= 100  # room for detailed human models (hands included) and humanoid robots


def test_oversized_file_is_refused_before_parsing(tmp_path: Path) -> None:
    urdf = tmp_path / "padded.urdf"
    chain_urdf(urdf, 3)
    with urdf.open("a") as f:
        f.write("<!--" + "x" * URDF_MAX_BYTES + "-->")
    with pytest.raises(URDFError, match="MB, larger than"):
        Skeleton.from_urdf(urdf)


def test_clip_naming_a_huge_urdf_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``humim track`` on a scene.json naming the chain: a ClipError naming the URDF, no MemoryError traceback."""
    import cv2

    from humim.camera import Camera
    from humim.cli import main
    from humim.io import load_clip, write_scene

    clip = tmp_path / "clip"
    (clip / "frames").mkdir(parents=True)
    cam = Camera.look_at([2.5, 0.0, 0.5], [0.0, 0.0, 0.4], width=64, height=48)
    write_scene(clip, cam, 10.0)
    scene = json.loads((clip / "scene.json").read_text())
    scene["urdf"] = str(chain_urdf(tmp_path / "chain.urdf", 1000))
    (clip / "scene.json").write_text(json.dumps(scene))
    for i in range(2):
        cv2.imwrite(str(clip / "frames" / f"{i:04d}.png"), np.full((48, 64, 3), 90, np.uint8))
    with pytest.raises(ClipError, match="1000 degrees of freedom"):
        load_clip(clip)
    assert main(["track", str(clip), "--out", str(tmp_path / "res")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "degrees of freedom" in err[0] and "Traceback" not in err[0]
