"""Errors of the machine: one line naming the file and the cause, exit 3, nothing half-written.

Disk full, permission denied and out of memory are made real in a subprocess
(`helpers_machine`); sizes that cannot fit are refused before any work.
"""

from __future__ import annotations

import json
import re
import sys

import numpy as np
import pytest

import helpers_machine as hm
from pipeline.cli.main import main
from pipeline.errors import ResourceError
from pipeline.surface_io import Heightfield, save_surface

from ga_helpers import tiny_design
from helpers import small_cell, write_design
from run_state import assert_same_state, run_state

EXIT_MACHINE = 3

SHAPE_DESIGN = small_cell("shape-small") + """\
[geometry]
efficiency_photons = 0
"""


def _one_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def _shape_inputs(tmp_path):
    design = tmp_path / "shape.toml"
    design.write_text(SHAPE_DESIGN)
    surface = tmp_path / "surface.npz"
    save_surface(surface, Heightfield.from_function(
        30.0, 24.0, 12, 12, lambda X, Y: 9.0 - 0.01 * ((X - 15) ** 2 + (Y - 12) ** 2)))
    return design, surface


def test_shape_on_a_full_disk(tmp_path):
    design, surface = _shape_inputs(tmp_path)
    disk = tmp_path / "disk"
    disk.mkdir()
    mechanism, [r] = hm.run_on_small_disk(disk, [{
        "cmd": hm.pipeline_cmd("shape", design, "--surface", surface, "--out", disk / "out"),
        "size": "150k", "fsize": 150_000}])
    assert r["rc"] == EXIT_MACHINE, (mechanism, r["stderr"])
    line = _one_line(r["stderr"])
    cause = "no space left on the device" if mechanism.startswith("tmpfs") else "file too large"
    assert line.startswith(f"pipeline shape: {disk / 'out'}/reflector") and cause in line, line
    assert "nothing" not in line or "half-written" in line
    assert r["files"] == {}, r["files"]          # no output, no temporary left behind


def test_optimize_on_a_full_disk_then_resume_is_bit_identical(tmp_path):
    # a disk with room for one checkpoint and its temporary, but not for two: it fills
    # when the second checkpoint is written next to the first
    path = tiny_design(tmp_path, generations=4, population=40, face="x0")
    path.write_text(path.read_text().replace("modes = 4", "modes = 8"))
    from pipeline.design import load_design
    from pipeline.ga.run import optimize

    optimize(load_design(path), tmp_path / "ref")
    size = (tmp_path / "ref" / "checkpoint.npz").stat().st_size
    disk = tmp_path / "disk"
    disk.mkdir()
    out = disk / "out"
    first = {"cmd": hm.pipeline_cmd("optimize", path, "--out", out, "--quiet"),
             "size": f"{(3 * size // 2 + 16_384) // 1024}k", "fsize": size // 2}
    mechanism, [r] = hm.run_on_small_disk(disk, [first])
    assert r["rc"] == EXIT_MACHINE, r["stderr"]
    line = _one_line(r["stderr"])
    assert line.startswith(f"pipeline optimize: {out}/checkpoint.npz: ") and "--resume" in line, line
    assert not any(name.startswith("out/.") for name in r["files"]), r["files"]   # no temporary
    assert "out/surface.npz" not in r["files"]
    resumed = "out/checkpoint.npz" in r["files"]
    if mechanism.startswith("tmpfs"):
        assert resumed  # the disk filled mid-run, after a complete generation
    # free space (a bigger file system / no file-size limit), then continue where it stopped
    again = {"cmd": hm.pipeline_cmd("optimize", path, "--out", out, "--quiet", *(["--resume"] if resumed else [])),
             "size": "16m", "fsize": 1 << 30, "copy_to": tmp_path / "copy"}
    _, [_, r2] = hm.run_on_small_disk(disk, [first, again])
    assert r2["rc"] == 0, r2["stderr"]
    assert_same_state(run_state(tmp_path / "ref"), run_state(tmp_path / "copy" / "out"))


@pytest.fixture()
def read_only(tmp_path):
    prefix = hm.unprivileged_prefix()
    if prefix is None:
        pytest.skip("running as root without `unshare --map-user`: permissions cannot be made to apply")
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    yield prefix, folder
    folder.chmod(0o755)


@pytest.mark.parametrize("command", ["shape", "optimize"])
def test_a_folder_without_write_permission(tmp_path, read_only, command):
    import subprocess

    prefix, folder = read_only
    if command == "shape":
        design, surface = _shape_inputs(tmp_path)
        args = ["shape", design, "--surface", surface, "--out", folder / "out"]
    else:
        args = ["optimize", tiny_design(tmp_path, generations=1), "--out", folder / "out", "--quiet"]
    p = subprocess.run(prefix + hm.pipeline_cmd(*args), capture_output=True, text=True, env=hm.env(),
                       cwd=hm.ROOT, timeout=300)
    assert p.returncode == EXIT_MACHINE, p.stderr
    line = _one_line(p.stderr)
    assert line.startswith(f"pipeline {command}: {folder / 'out'}: permission denied"), line
    assert list(folder.iterdir()) == []


def test_out_of_memory_is_one_line(tmp_path):
    """A size no estimate covers (here 2 x 10^8 rays up through the window) meets a real memory limit."""
    import helpers_verify as hv

    design, _ = hv.make_part(tmp_path / "part", verify="frame_rays = 200000000")
    p = hm.run_with_memory_limit(2 * 10**9, "verify", design, "--mesh", tmp_path / "part" / "reflector.stl",
                                 "--out", tmp_path / "out")
    assert p.returncode == EXIT_MACHINE, p.stderr
    assert _one_line(p.stderr).startswith(f"pipeline verify: {design}: out of memory")
    assert not (tmp_path / "out").exists()


def _holds_every_photon(engine: str) -> bool:
    """True while the engine holds all its photons at once (no batches): then counts are refused."""
    from pipeline.resources import photons_held

    return photons_held(engine, 10**13) == 10**13


def test_trace_memory_is_flat_or_refused():
    from pipeline import resources

    for engine in ("kernel", "mesh", "geant4"):
        small, huge = resources.trace_bytes(engine, 10**6), resources.trace_bytes(engine, 10**13)
        if _holds_every_photon(engine):
            assert huge == pytest.approx(small * 10**7)
        else:  # batches: one batch's memory whatever the count
            assert huge == resources.trace_bytes(engine, resources.photons_held(engine, 10**13))

    # Geant4's workers get every photon at once (not a kernel's or a mesh engine's batch)
    assert _holds_every_photon("geant4")
    with pytest.raises(ResourceError, match="geant4 engine"):
        resources.check_trace("geant4", 10**13)


def test_photons_beyond_the_memory_limit_are_refused_or_traced_in_flat_memory(tmp_path):
    """Under a 2 GB memory limit: 10^9 photons held at once are refused up front (one line);
    an engine that traces in batches instead runs more photons than one batch holds."""
    from pipeline.resources import photons_held

    design = write_design(tmp_path)
    if _holds_every_photon("kernel"):
        p = hm.run_with_memory_limit(2 * 10**9, "trace", design, "--flat", "10", "--photons", 10**9)
        assert p.returncode == EXIT_MACHINE, p.stderr
        line = _one_line(p.stderr)
        assert "--photons" in line and "needs at least 14 GB" in line, line
        have = float(re.search(r"this machine has ([0-9.]+) GB available", line)[1])
        assert 0 < have <= 2.0  # the memory limit, not the machine's memory
        return
    photons = photons_held("kernel", 10**12) + 100_000           # one batch and a bit more
    p = hm.run_with_memory_limit(2 * 10**9, "trace", design, "--flat", "14.5", "--photons", photons,
                                 "--json", timeout=300)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["photons"] == photons


@pytest.mark.parametrize("args, needle", [
    (["optimize", "{design}", "--out", "{out}", "--set", "surface.nx=1024", "--set", "surface.ny=1024",
      "--population", "100000"], "surface.nx, surface.ny: a 1024 x 1024 grid for 100000 individuals"),
    (["optimize", "{design}", "--out", "{out}", "--photons", str(10**12)], "ga.photons"),
    (["run", "{design}", "--out", "{out}", "--photons", str(10**12)], "ga.photons"),
])
def test_sizes_that_cannot_fit_are_refused_up_front(tmp_path, capsys, args, needle):
    # (photon counts of a trace are not among them: the engines trace in batches, in flat memory)
    design = write_design(tmp_path)
    out = tmp_path / "out"
    argv = [a.format(design=design, out=out) for a in args]
    assert main(argv) == EXIT_MACHINE
    line = _one_line(capsys.readouterr().err)
    assert needle in line and "needs at least" in line and "available" in line, line
    assert not out.exists()


def test_a_grid_beyond_any_machine_is_refused_up_front(tmp_path, capsys):
    """200,000 x 200,000 nodes (which once hung building the chromosome): one line, nothing written."""
    design = write_design(tmp_path)
    out = tmp_path / "out"
    code = main(["optimize", str(design), "--out", str(out), "--set", "surface.nx=200000",
                 "--set", "surface.ny=200000"])
    line = _one_line(capsys.readouterr().err)
    # the [surface] schema bounds the grid (bad input, 2); past it, the memory check (3)
    assert (code, "surface.nx" in line) in ((2, True), (EXIT_MACHINE, True)), (code, line)
    assert not out.exists()


def test_a_surface_too_large_to_shape_is_refused_before_loading(tmp_path, capsys):
    # 40,000 x 40,000 nodes of z (12.8 GB of heights) are too large to write here: a real npz
    # header that says so is enough, since the check reads only the header
    import zipfile

    path = tmp_path / "huge.npz"
    header = np.lib.format.header_data_from_array_1_0(np.zeros((1, 1)))
    header["shape"] = (40_000, 40_000)
    with zipfile.ZipFile(path, "w") as zf, zf.open("z.npy", "w") as fh:
        np.lib.format.write_array_header_1_0(fh, header)
    design, _ = _shape_inputs(tmp_path)
    assert main(["shape", str(design), "--surface", str(path), "--out", str(tmp_path / "out")]) == EXIT_MACHINE
    line = _one_line(capsys.readouterr().err)
    assert f"{path}: shaping a surface of 1,600,000,000 grid nodes needs at least" in line
    assert not (tmp_path / "out").exists()


def test_the_help_documents_the_machine_exit_code(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "3    the machine refused: disk full, permission denied, out of memory" in out
    assert sys.modules["pipeline.errors"].EXIT_MACHINE == EXIT_MACHINE
