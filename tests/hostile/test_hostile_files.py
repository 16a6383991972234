"""Hostile and broken files through every consumer: one line naming the file (and the field), a non-zero exit.

Table-driven: each broken route, exported actor, DEM and recording goes through its loader, the
command-line programs that take it (``xt28-bringup``, ``xt28-evaluate``, ``xt28-dem info``,
``xt28-report``, ``xt28-mcap-recover``) and the node that reads it (``waypoint_node``, ``policy_node``,
``sim_node``: their ``main`` in this process; as installed programs in ``test_nodes_refuse_broken_files``).
"""

from __future__ import annotations

import io
import itertools
import json
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from ros_domains import ros_domain

from xt28_policy.actor import SHIPPED_POLICY
from xt28_policy.errors import ExportError
from xt28_policy.export import load_exported
from xt28_sim.dem import Dem, load_dem, save_dem
from xt28_sim.errors import TerrainError
from xt28_waypoints.route import RouteFileError, load_route

GOOD_WAYPOINT = "  - {x: 1.0, y: 0.0, heading_deg: 0.0}\n"
BOMB = "".join(f"{c}: &{c} [{','.join([f'*{p}'] * 9) if p else ','.join(['lol'] * 9)}]\n"
               for p, c in zip([""] + list("abcdefg"), "abcdefgh", strict=True)) + "waypoints: *h\n"

#: name -> (file name, content, what the one-line message must say)
ROUTES = {
    "deep nesting": ("deep.yaml", "waypoints: " + "[" * 5000 + "]" * 5000 + "\n", "nested deeper"),
    "not UTF-8": ("latin1.yaml", "name: f\xf6rest\nwaypoints:\n".encode("latin-1") + GOOD_WAYPOINT.encode(),
                  "not UTF-8"),
    "alias bomb": ("bomb.yaml", BOMB, "nested deeper"),
    "alias": ("alias.yaml", "a: &a {x: 1.0, y: 0.0, heading_deg: 0.0}\nwaypoints: [*a, *a]\n", "aliases"),
    "too big": ("big.yaml", "waypoints:\n" + GOOD_WAYPOINT * 40_000, "at most 1048576 bytes"),
    "far away": ("far.yaml", "waypoints:\n  - {x: 1.0e+300, y: 0.0, heading_deg: 0.0}\n", "field 'x'"),
    "not a number": ("nan.csv", "x,y,heading_deg\n1,2,abc\n", "field 'heading_deg'"),
    "too many waypoints": ("many.csv", "x,y,heading_deg\n" + "1,0,0\n" * 10_001, "10001 waypoints, at most 10000"),
}


def _write(folder: Path, name: str, content) -> Path:
    path = folder / name
    (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    return path


def _one_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one line, got {len(lines)}:\n{text[:2000]}"
    assert "Traceback" not in text
    return lines[0]


_domains = itertools.count()


def _node_refuses(main, prog: str, parameter: str, value, monkeypatch, capsys) -> str:
    """Run a node's ``main`` here with ``-p parameter:=value``: it must exit with status 2 before spinning and
    print one line, which is returned."""
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain(os.getpid() * 17 + next(_domains))))
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(["--ros-args", "-p", f"{parameter}:={value}"])
    assert e.value.code == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"{prog}: ") and len(line) < 1000, line  # (not the 398 MB line of an alias bomb)
    return line


def _report_refuses(option: str, path: Path, folder: Path, capsys) -> str:
    """``xt28-report REC --<option> path`` (REC any file: the option is refused first): status 2 and one line."""
    from xt28_policy.recording_report import main as report

    recording = _write(folder, "any.mcap", b"")
    capsys.readouterr()
    assert report([str(recording), f"--{option}", str(path)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-report: ") and str(path) in line
    return line


@pytest.mark.parametrize("case", ROUTES)
def test_broken_route(case, tmp_path, capsys, monkeypatch):
    from xt28_policy.bringup import main as bringup
    from xt28_waypoints.waypoint_node import main as waypoint_node

    name, content, says = ROUTES[case]
    path = _write(tmp_path, name, content)
    t0 = time.monotonic()
    with pytest.raises(RouteFileError, match=says) as e:
        load_route(path)
    assert str(path) in str(e.value) and len(str(e.value)) < 400
    assert time.monotonic() - t0 < 5.0  # refused at once, not after parsing gigabytes
    capsys.readouterr()
    assert bringup(["--route", str(path), "--policy", "classical", "--out", str(tmp_path / "x.mcap")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-bringup: error:") and str(path) in line and says in line
    line = _node_refuses(waypoint_node, "waypoint_node", "route_file", path, monkeypatch, capsys)
    assert str(path) in line and says in line
    assert says in _report_refuses("route", path, tmp_path, capsys)


def test_route_off_its_terrain_is_refused_before_any_node(tmp_path, capsys):
    from xt28_policy.bringup import main as bringup

    path = _write(tmp_path, "off.yaml", "start: {x: 0.0, y: 0.0, heading_deg: 0.0}\nwaypoints:\n"
                                        "  - {x: 5000.0, y: 0.0, heading_deg: 0.0}\n")
    assert load_route(path).waypoints[0].x == 5000.0  # a valid file
    assert bringup(["--route", str(path), "--policy", "classical", "--out", str(tmp_path / "x.mcap")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "waypoint 0 at (5000, 0) m is off terrain" in line and str(path) in line  # (the file named)
    assert not (tmp_path / "x.mcap").exists()


# ------------------------------------------------------------------ exported actors
def _rehash(folder: Path) -> None:
    import hashlib

    meta = json.loads((folder / "policy.json").read_text())
    meta["weights_sha256"] = hashlib.sha256((folder / "policy.pt").read_bytes()).hexdigest()
    (folder / "policy.json").write_text(json.dumps(meta))


def _edit_meta(change):
    def apply(folder: Path) -> None:
        meta = json.loads((folder / "policy.json").read_text())
        change(meta)
        (folder / "policy.json").write_text(json.dumps(meta))
    return apply


def _truncate(folder: Path) -> None:
    pt = folder / "policy.pt"
    pt.write_bytes(pt.read_bytes()[: pt.stat().st_size // 2])


def _nan_weights(folder: Path) -> None:
    state = torch.load(folder / "policy.pt", weights_only=True)
    next(iter(state.values())).view(-1)[0] = float("nan")
    torch.save(state, folder / "policy.pt")
    _rehash(folder)


def _pickle_payload(folder: Path) -> None:
    class Boom:
        def __reduce__(self):
            return (print, ("this must never run",))

    buf = io.BytesIO()
    torch.save({"x": Boom()}, buf)
    (folder / "policy.pt").write_bytes(buf.getvalue())
    _rehash(folder)


ACTORS = {
    "truncated": (_truncate, "does not match field 'weights_sha256'"),
    "truncated, hash updated": (lambda f: (_truncate(f), _rehash(f)), "do not load"),
    "empty weights": (lambda f: (f / "policy.pt").write_bytes(b""), "has 0 bytes"),
    "empty metadata": (lambda f: (f / "policy.json").write_text(""), "has 0 bytes"),
    "huge metadata": (lambda f: (f / "policy.json").write_text(" " * (2 << 20)), "has 2097152 bytes, expected 1.."),
    "other layout": (_edit_meta(lambda m: m.update(layout_version=99)), "layout version 99"),
    "field types": (_edit_meta(lambda m: m["network"].update(cnn_channels="16,32")), "network.cnn_channels"),
    "float layer": (_edit_meta(lambda m: m["network"].update(pi_layers=[128.5, 128])), "network.pi_layers"),
    "unknown residual": (_edit_meta(lambda m: m.update(residual="pid")), "field 'residual'"),
    "unknown residual group": (_edit_meta(lambda m: m.update(residual="classical", residual_channels=["tracks"])),
                               "field 'residual_channels'"),
    "unknown residual target": (_edit_meta(lambda m: m.update(residual="classical", residual_on="gains")),
                                "field 'residual_on'"),
    "nested residual groups": (_edit_meta(lambda m: m.update(residual="classical",
                                                              residual_channels_trained=[["wheels"]])),
                               "field 'residual_channels_trained'"),
    "unknown controller field": (_edit_meta(lambda m: m.update(residual="classical",
                                                                classical_config={"gain": 1.0})),
                                 "unknown ClassicalConfig field 'gain'"),
    "controller field type": (_edit_meta(lambda m: m.update(residual="classical",
                                                            classical_config={"approach_lookahead_m": "2"})),
                              "field 'approach_lookahead_m'"),
    "controller of no residual": (_edit_meta(lambda m: m.update(residual=None, classical_config={},
                                                                 residual_channels=None,
                                                                 residual_channels_trained=None)),
                                  "field 'classical_config'"),
    "deep JSON": (lambda f: (f / "policy.json").write_text('{"format": "xt28-actor", "x": ' + "[" * 5000 +
                                                          "]" * 5000 + "}"), "nested 5001 levels"),
    "not UTF-8": (lambda f: (f / "policy.json").write_bytes(b'{"format": "\xff"}'), "not UTF-8"),
    "NaN weights": (_nan_weights, "NaN or inf"),
    "pickle payload": (_pickle_payload, "do not load"),
}


@pytest.mark.parametrize("case", ACTORS)
def test_broken_actor(case, tmp_path, capsys, monkeypatch):
    from xt28_policy.bringup import main as bringup
    from xt28_policy.evaluate import main as evaluate
    from xt28_policy.experiments.cli import main as experiments
    from xt28_policy.policy_node import main as policy_node

    folder = tmp_path / "actor"
    folder.mkdir()
    for suffix in (".pt", ".json"):
        shutil.copy(SHIPPED_POLICY.with_suffix(suffix), folder / f"policy{suffix}")
    damage, says = ACTORS[case]
    damage(folder)
    pt = folder / "policy.pt"
    with pytest.raises(ExportError, match=says) as e:
        load_exported(pt)
    assert str(folder) in str(e.value)
    capsys.readouterr()
    assert evaluate([str(pt), "--episodes", "1"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-evaluate: error:") and str(folder) in line
    assert bringup(["--policy", str(pt), "--out", str(tmp_path / "x.mcap")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-bringup: error:") and str(folder) in line
    assert str(folder) in _node_refuses(policy_node, "policy_node", "actor", pt, monkeypatch, capsys)
    assert experiments(["run", "bump", "--actor", str(pt), "--out", str(tmp_path / "exp")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-experiments: error:") and str(folder) in line
    assert "this must never run" not in capsys.readouterr().out


#: name -> (content of a classical:FILE.json controller configuration, what the one-line message must say)
CONTROLLER_CONFIGS = {
    "unknown field": ('{"gain": 1.0}', "unknown ClassicalConfig field 'gain'"),
    "field type": ('{"cruise_speed_mps": "fast"}', "field 'cruise_speed_mps'"),
    "not finite": ('{"cruise_speed_mps": NaN}', "field 'cruise_speed_mps'"),
    "not an object": ("[0.5]", "must be an object of ClassicalConfig fields"),
    "not JSON": ("{cruise_speed_mps: 0.5}", "is not valid JSON"),
    "deep JSON": ('{"x": ' + "[" * 5000 + "]" * 5000 + "}", "is not valid JSON"),
    "not UTF-8": (b'{"cruise_speed_mps": "\xff"}', "is not valid JSON"),
    "too big": (" " * 100_000, "expected at most 65536"),
    "huge number": ('{"cruise_speed_mps": 1' + "0" * 400 + "}", "field 'cruise_speed_mps'"),
    "5000 digits": ('{"cruise_speed_mps": 1' + "0" * 5000 + "}", "is not valid JSON"),
    "a billion arcs": ('{"n_arcs": 1000000000}', "field 'n_arcs'"),
    "missing": (None, "not found"),
}


@pytest.mark.parametrize("case", CONTROLLER_CONFIGS)
def test_broken_controller_configuration(case, tmp_path, capsys):
    from xt28_policy.actor import load_actor
    from xt28_policy.bringup import main as bringup
    from xt28_policy.evaluate import main as evaluate

    content, says = CONTROLLER_CONFIGS[case]
    path = tmp_path / "tuned.json"
    if content is not None:
        _write(tmp_path, "tuned.json", content)
    spec = f"classical:{path}"
    with pytest.raises(ExportError, match=says) as e:
        load_actor(spec)
    assert str(path) in str(e.value)
    capsys.readouterr()
    assert evaluate([spec, "--episodes", "1"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-evaluate: error:") and str(path) in line and says in line
    assert bringup(["--policy", spec, "--out", str(tmp_path / "x.mcap")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-bringup: error:") and str(path) in line


def test_shipped_actor_still_loads():
    assert load_exported(SHIPPED_POLICY).metadata["layout_version"] == 1


# ------------------------------------------------------------------ DEMs
def _dem_payload(tmp_path: Path) -> dict:
    heights = np.add.outer(np.linspace(0, 2, 60), np.linspace(0, 1, 50))
    path = save_dem(tmp_path / "good.npz", Dem(heights, 0.5, (100.0, 200.0), "EPSG:2154", "test", {"a": 1.0}))
    with np.load(path) as data:
        return {k: data[k] for k in data}


def _bad_crc(tmp_path: Path, path: Path) -> None:
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("heights_mm.npy")
    at = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size // 2
    raw[at] ^= 0xFF
    path.write_bytes(bytes(raw))


DEMS = {
    "missing key": (lambda p: p.pop("heights_mm"), "field 'heights_mm' is missing"),
    "string values": (lambda p: p.update(resolution_m=np.array("abc")), "field 'resolution_m' has type"),
    "resolution 0": (lambda p: p.update(resolution_m=np.array(0.0)), "field 'resolution_m' = 0.0 m"),
    "NaN origin": (lambda p: p.update(origin_xy=np.array([np.nan, 0.0])), "field 'origin_xy' is not finite"),
    "stats not JSON": (lambda p: p.update(stats_json=np.array("{")), "field 'stats_json' is not valid JSON"),
    "huge stats": (lambda p: p.update(stats_json=np.array("{" + " " * 500_000 + "}")),
                   "field 'stats_json' unpacks to 2000"),  # (numpy's strings: 4 bytes a character)
}


@pytest.mark.parametrize("case", [*DEMS, "bad CRC", "not a zip"])
def test_broken_dem(case, tmp_path, capsys, monkeypatch):
    from xt28_policy.bringup import main as bringup
    from xt28_policy.evaluate import main as evaluate
    from xt28_policy.experiments.cli import main as experiments
    from xt28_sim.scan.cli import main as dem_cli
    from xt28_sim.sim_node import main as sim_node

    path = tmp_path / "broken.npz"
    if case in DEMS:
        payload = _dem_payload(tmp_path)
        change, says = DEMS[case]
        change(payload)
        np.savez_compressed(path, **payload)
    elif case == "bad CRC":
        save_dem(path, Dem(np.random.default_rng(0).normal(size=(80, 80)), 0.5, (0.0, 0.0)))
        _bad_crc(tmp_path, path)
        says = "field 'heights_mm' cannot be read"
    else:
        path.write_text("not a DEM")
        says = "is not a readable .npz DEM"
    with pytest.raises(TerrainError, match=says) as e:
        load_dem(path)
    assert str(path) in str(e.value)
    capsys.readouterr()
    assert dem_cli(["info", str(path)]) == 1
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-dem: error:") and str(path) in line
    assert bringup(["--terrain", str(path), "--policy", "classical", "--out", str(tmp_path / "x.mcap")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-bringup: error:") and str(path) in line and says in line
    assert evaluate(["classical", "--terrain", str(path), "--episodes", "1"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-evaluate: error:") and str(path) in line and says in line
    assert says in _report_refuses("terrain", path, tmp_path, capsys)
    line = _node_refuses(sim_node, "sim_node", "terrain", path, monkeypatch, capsys)
    assert str(path) in line and says in line
    assert experiments(["run", "rough", "--terrain", str(path), "--out", str(tmp_path / "exp")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-experiments: error:") and str(path) in line and says in line


def test_dem_that_unpacks_to_too_much_is_refused_before_it_is_unpacked(tmp_path, monkeypatch):
    """A compressed archive is small on disk and may unpack to anything: the sizes in its directory are checked
    against the limit first (here 500 kB: a flat 500 x 500 DEM, a few kB on disk, unpacks to 1 MB)."""
    from xt28_sim import dem

    path = save_dem(tmp_path / "bomb.npz", Dem(np.zeros((500, 500)), 0.5, (0.0, 0.0)))
    assert path.stat().st_size < 20_000
    monkeypatch.setattr(dem, "MAX_DEM_UNPACKED_BYTES", 500_000)
    read, load = [], np.load
    monkeypatch.setattr(dem.np, "load", lambda *a, **k: read.append(a) or load(*a, **k))
    with pytest.raises(TerrainError, match=r"unpacks to 100\d{4} bytes, at most 500000") as e:
        load_dem(path)
    assert str(path) in str(e.value) and not read  # refused from the directory, before any member was read


def test_dem_info_prints_valid_json_for_non_finite_stats(tmp_path, capsys):
    from xt28_sim.scan.cli import main as dem_cli

    path = save_dem(tmp_path / "d.npz", Dem(np.zeros((10, 10)), 0.5, (0.0, 0.0), stats={"slope_mean_deg": np.nan}))
    assert dem_cli(["info", str(path)]) == 0
    info = json.loads(capsys.readouterr().out)  # NaN is not JSON: printed as null
    assert info["stats"]["slope_mean_deg"] is None


# ------------------------------------------------------------------ recordings
def _mcap(path: Path, schema_text: bytes, payload: bytes) -> Path:
    """An MCAP with one /xt28/odom channel (nav_msgs/msg/Odometry) and three messages of ``payload``."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("nav_msgs/msg/Odometry", "ros2msg", schema_text)
        channel = writer.register_channel("/xt28/odom", "cdr", schema)
        for k in range(3):
            writer.add_message(channel, log_time=k, data=payload, publish_time=k)
        writer.finish()
    return path


def _odometry_schema() -> bytes:
    from xt28_msgs_py.mcap_schema import message_definition

    return message_definition("nav_msgs/msg/Odometry").encode()


#: name -> (make the file in a folder, what xt28-report's one line must say, xt28-mcap-recover's exit status)
RECORDINGS = {
    "empty": (lambda d: _write(d, "r.mcap", b""), "is not a readable MCAP file", 2),
    "random bytes": (lambda d: _write(d, "r.mcap", np.random.default_rng(0).bytes(5000)),
                     "is not a readable MCAP file", 2),
    "text": (lambda d: _write(d, "r.mcap", "not a recording\n"), "is not a readable MCAP file", 2),
    "garbage payload": (lambda d: _mcap(d / "r.mcap", _odometry_schema(), b"\x00\x01\x00\x00" + bytes([7] * 13)),
                        "does not decode as nav_msgs/msg/Odometry", 0),
    "hostile schema": (lambda d: _mcap(d / "r.mcap", b"this is not ) a schema [[[", b"\x00\x01\x00\x00"),
                       "the schema of /xt28/odom (nav_msgs/msg/Odometry) does not parse", 0),
}


@pytest.mark.parametrize("case", RECORDINGS)
def test_broken_recording(case, tmp_path, capsys):
    """xt28-report: one line naming the file, exit 2; xt28-mcap-recover copies what is an MCAP (it does not
    decode payloads) and refuses what is not, in one line."""
    from xt28_msgs_py.recovery import main as recover
    from xt28_policy.recording_report import main as report

    make, says, recover_status = RECORDINGS[case]
    path = make(tmp_path)
    assert report([str(path), "--out", str(tmp_path / "r.png")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("xt28-report:") and str(path) in line and says in line, line
    assert len(line) < 400
    assert recover([str(path), "-o", str(tmp_path / "recovered.mcap")]) == recover_status
    out = capsys.readouterr()
    if recover_status:
        line = _one_line(out.err)
        assert line.startswith("xt28-mcap-recover:") and str(path) in line


# ------------------------------------------------------------------ the nodes
@pytest.mark.parametrize("node, argument, make", [
    ("waypoint_node", "route_file", lambda d: _write(d, "deep.yaml", ROUTES["deep nesting"][1])),
    ("policy_node", "actor", lambda d: _actor_with(d, _truncate)),
])
def test_nodes_refuse_broken_files(node, argument, make, tmp_path):
    path = make(tmp_path)
    out = subprocess.run([sys.executable, "-m", f"xt28_{'waypoints' if node == 'waypoint_node' else 'policy'}.{node}",
                          "--ros-args", "-p", f"{argument}:={path}"], capture_output=True, text=True, timeout=120,
                         env={**__import__("os").environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert out.returncode == 2, out.stderr[-2000:]
    line = _one_line(out.stderr)
    assert line.startswith(f"{node}:") and str(path.parent) in line


def _actor_with(folder: Path, damage) -> Path:
    for suffix in (".pt", ".json"):
        shutil.copy(SHIPPED_POLICY.with_suffix(suffix), folder / f"policy{suffix}")
    damage(folder)
    return folder / "policy.pt"
