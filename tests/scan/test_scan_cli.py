"""``xt28-dem``: the happy paths, and every bad input -> exit 1, one line naming the input, no output file."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scan_helpers import FOREST_OFFSET, make_las, make_plane_points, scan_path, write_forest

from xt28_sim.dem import load_dem
from xt28_sim.scan.cli import main


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(["-q", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _assert_four_apart(summary_file: Path, size_m: float) -> None:
    """Four patches in the summary ``xt28-dem patches`` wrote, no two of them overlapping."""
    summary = json.loads(summary_file.read_text())
    assert len(summary) == 4
    for i, a in enumerate(summary):
        for b in summary[i + 1 :]:
            assert abs(a["x0"] - b["x0"]) >= size_m - 1e-6 or abs(a["y0"] - b["y0"]) >= size_m - 1e-6


@pytest.fixture(scope="module")
def forest(tmp_path_factory) -> Path:
    """A synthetic airborne scan of a 60 m forest with classes (``scan_helpers.write_forest``): the real scans'
    stand-in, so that every path of ``xt28-dem`` is tested without them."""
    return write_forest(tmp_path_factory.mktemp("forest"))[0]


def test_build_a_patch_of_a_synthetic_scan_with_preview_and_info(tmp_path, capsys, forest):
    x0, y0 = FOREST_OFFSET[:2]
    out, png = tmp_path / "p.npz", tmp_path / "p.png"
    rc, stdout, err = _run(capsys, "build", str(forest), str(out), "--resolution", "0.2", "--patch",
                           str(x0 + 10), str(y0 + 10), "40", "--preview", str(png))
    assert rc == 0, err
    dem = load_dem(out)
    assert dem.heights.shape == (200, 200) and dem.resolution_m == 0.2
    assert 4 < json.loads(stdout)["slope_mean_deg"] < 15 and png.stat().st_size > 10_000  # (the 10 % slope: 5.7 deg)
    rc, stdout, _ = _run(capsys, "info", str(out))
    assert rc == 0 and json.loads(stdout)["shape"] == [200, 200]
    rc, stdout, _ = _run(capsys, "info", str(forest))
    assert rc == 0 and json.loads(stdout)["classes"]["2"] == 60_000


def test_patches_of_a_synthetic_scan_are_non_overlapping(tmp_path, capsys, forest):
    rc, _, err = _run(capsys, "patches", str(forest), str(tmp_path / "out"), "--size", "20", "--resolution", "0.5",
                      "--count", "4", "--max-far", "0.2")
    assert rc == 0, err
    _assert_four_apart(tmp_path / "out" / "forest_patches.json", 20)


def test_build_a_patch_with_preview_and_info(tmp_path, capsys, chablais3):
    x0, _, y0, _ = chablais3.bounds
    out, png = tmp_path / "p.npz", tmp_path / "p.png"
    argv = [
        "build",
        str(scan_path("chablais3")),
        str(out),
        "--resolution",
        "0.2",
        "--patch",
        str(x0 + 5),
        str(y0 + 5),
        "40",
    ]
    rc, stdout, err = _run(capsys, *argv, "--preview", str(png))
    assert rc == 0, err
    dem = load_dem(out)
    assert dem.heights.shape == (200, 200) and dem.resolution_m == 0.2 and dem.crs == "EPSG:2154"
    assert json.loads(stdout)["slope_mean_deg"] > 10 and png.stat().st_size > 10_000
    rc, stdout, _ = _run(capsys, "info", str(out))
    assert rc == 0 and json.loads(stdout)["shape"] == [200, 200]
    rc, stdout, _ = _run(capsys, "info", str(scan_path("chablais3")))
    assert rc == 0 and json.loads(stdout)["classes"]["2"] == 8047


def test_patches_are_non_overlapping(tmp_path, capsys):
    rc, _, err = _run(
        capsys,
        "patches",
        str(scan_path("chablais3")),
        str(tmp_path / "out"),
        "--size",
        "30",
        "--resolution",
        "0.5",
        "--count",
        "4",
        "--max-far",
        "0.2",
    )
    assert rc == 0, err
    _assert_four_apart(tmp_path / "out" / "chablais3_patches.json", 30)


def _truncated_laz(tmp_path: Path, scan: Path) -> Path:
    data = scan.read_bytes()
    bad = tmp_path / "truncated.laz"
    bad.write_bytes(data[: len(data) // 2])
    return bad


def _corrupt_laz(tmp_path: Path, scan: Path) -> Path:
    data = bytearray(scan.read_bytes())
    data[4000:60000] = bytes(56000)  # zero out compressed chunks after the header
    bad = tmp_path / "corrupt.laz"
    bad.write_bytes(bytes(data))
    return bad


def _empty_xyz(tmp_path: Path, scan: Path) -> Path:
    path = tmp_path / "empty.xyz"
    path.write_text("")
    return path


def _empty_las(tmp_path: Path, scan: Path) -> Path:
    return make_las(tmp_path / "empty.las", np.zeros((0, 3)))


def _no_ground_las(tmp_path: Path, scan: Path) -> Path:
    pts = make_plane_points(100)
    return make_las(tmp_path / "vegetation.las", pts, np.full(100, 5))


#: (make(tmp_path, a synthetic scan) -> the input, extra arguments, what the one line says)
BAD_INPUTS = {
    "missing": (lambda t, _: t / "nope.laz", [], "does not exist"),
    "unsupported": (lambda t, _: (t / "cloud.txt").write_text("1 2 3\n") and t / "cloud.txt", [],
                    "unsupported extension"),
    "empty_xyz": (_empty_xyz, [], "empty"),
    "empty_las": (_empty_las, [], "empty"),
    "no_ground": (_no_ground_las, ["--ground", "class"], "no ground points"),
    "truncated": (_truncated_laz, [], "truncated"),
    "corrupt": (_corrupt_laz, [], "LAS/LAZ"),
    "zero_resolution": (lambda t, scan: scan, ["--resolution", "0"], "resolution"),
    "negative_resolution": (lambda t, scan: scan, ["--resolution=-0.1"], "resolution"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
@pytest.mark.parametrize("command", ["build", "patches"])
def test_bad_input_is_one_clear_line_and_no_output(tmp_path, capsys, forest, case, command):
    make, extra, expected = BAD_INPUTS[case]
    src = make(tmp_path, forest)
    out = tmp_path / ("out.npz" if command == "build" else "outdir")
    before = set(tmp_path.iterdir())
    rc, stdout, err = _run(capsys, command, str(src), str(out), *extra)
    assert rc == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("xt28-dem: error:")
    assert str(src) in lines[0] and expected in lines[0]
    assert not out.exists()
    assert set(tmp_path.iterdir()) == before  # no temp files either


def test_console_script_exit_status(tmp_path):
    exe = shutil.which("xt28-dem")
    cmd = [exe] if exe else [sys.executable, "-m", "xt28_sim.scan.cli"]
    res = subprocess.run(
        [*cmd, "build", str(tmp_path / "missing.laz"), str(tmp_path / "o.npz")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1 and "missing.laz" in res.stderr and not (tmp_path / "o.npz").exists()
