"""`pipeline shape`: bad surfaces are refused with exit 2 and one line; a slicer accepts the part."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from pipeline.cli.main import main
from pipeline.surface_io import Heightfield, save_surface
from helpers import small_cell

DESIGN = small_cell("shape-cli") + """\
[geometry]
efficiency_photons = 0
"""


def write_surface(path, x, y, z):
    np.savez(path, x=np.asarray(x, float), y=np.asarray(y, float), z=np.asarray(z, float))


@pytest.fixture()
def design_file(tmp_path):
    p = tmp_path / "design.toml"
    p.write_text(DESIGN)
    return p


def good_surface(n=12):
    return Heightfield.from_function(30.0, 24.0, n, n,
                                     lambda X, Y: 9.0 - 0.01 * ((X - 15) ** 2 + (Y - 12) ** 2))


def bad_surfaces():
    hf = good_surface()
    nan = hf.z.copy()
    nan[3, 4] = np.nan
    high = hf.z.copy()
    high[2, 2] = 10.5
    low = hf.z.copy()
    low[0, 0] = 0.0
    return {
        "nan": ((hf.x, hf.y, nan), "NaN"),
        "above the walls": ((hf.x, hf.y, high), "heights must lie in"),
        "on the window": ((hf.x, hf.y, low), "heights must lie in"),
        "grid mismatch": ((hf.x, hf.y, hf.z[:, :-1]), "expected shape"),
        "x short of the wall": ((hf.x * 0.9, hf.y, hf.z), "must run from 0 to 30"),
    }


@pytest.mark.parametrize("case", list(bad_surfaces()))
def test_bad_surface_exit_2_one_line_nothing_written(case, design_file, tmp_path, capsys):
    (x, y, z), message = bad_surfaces()[case]
    surface = tmp_path / "surface.npz"
    write_surface(surface, x, y, z)
    out = tmp_path / "out"
    code = main(["shape", str(design_file), "--surface", str(surface), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(surface) in lines[0] and message in lines[0], err
    assert not out.exists()


def test_missing_surface_and_bad_setting_exit_2(design_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["shape", str(design_file), "--surface", str(tmp_path / "none.npz"), "--out", str(out)]) == 2
    assert "no such surface file" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text(DESIGN + "thickness = -1.0\n")
    save_surface(tmp_path / "s.npz", good_surface())
    assert main(["shape", str(bad), "--surface", str(tmp_path / "s.npz"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "geometry.thickness" in err[0]
    assert not out.exists()


@pytest.fixture(scope="module")
def shaped(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    (root / "design.toml").write_text(DESIGN)
    save_surface(root / "surface.npz", good_surface(16))
    out = root / "out"
    code = main(["shape", str(root / "design.toml"), "--surface", str(root / "surface.npz"),
                 "--out", str(out)])
    return code, out


def test_shape_writes_every_file(shaped):
    code, out = shaped
    assert code == 0
    info = json.loads((out / "geometry.json").read_text())
    for name in ("reflector.stl", "reflector.3mf", "reflector.step", "reflector-print.stl"):
        assert (out / name).stat().st_size > 0
    assert (out / "reflector.stl").read_bytes()[:5] != b"solid"       # binary STL
    assert info["genus"] == 4 and info["bodies"] == 1


def _slicer_or_skip() -> str:
    exe = shutil.which("prusa-slicer")
    if exe is None:
        pytest.skip("prusa-slicer not on PATH")
    return exe


@pytest.mark.slicer
def test_prusa_slicer_info_reports_manifold(shaped):
    exe = _slicer_or_skip()
    code, out = shaped
    res = subprocess.run([exe, "--info", str(out / "reflector-print.stl")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "manifold = yes" in res.stdout, res.stdout[-2000:]


@pytest.mark.slicer
def test_prusa_slicer_slices_the_print_copy(shaped, tmp_path):
    exe = _slicer_or_skip()
    code, out = shaped
    gcode = tmp_path / "part.gcode"
    res = subprocess.run([exe, "--export-gcode", "--output", str(gcode), str(out / "reflector-print.stl")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-2000:])
    assert gcode.stat().st_size > 0


def test_out_that_is_a_file_exit_2(design_file, tmp_path, capsys):
    save_surface(tmp_path / "s.npz", good_surface())
    out = tmp_path / "taken"
    out.write_text("x")
    assert main(["shape", str(design_file), "--surface", str(tmp_path / "s.npz"), "--out", str(out)]) == 2
    assert "not a folder" in capsys.readouterr().err
