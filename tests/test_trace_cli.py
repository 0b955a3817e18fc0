"""`pipeline trace` through main(): JSON fields, engines, surfaces, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.cli.main import main
from pipeline.surface_io import Heightfield, save_surface
from pipeline.trace.surface_mesh import heightfield_mesh

from helpers import random_smooth, write_design

REQUIRED = {"efficiency", "stderr", "photons", "detected", "segments", "seconds", "engine"}


def _json(capsys):
    out = capsys.readouterr().out
    return json.loads(out)


def test_trace_flat_json(tmp_path, capsys):
    design = write_design(tmp_path)
    assert main(["trace", str(design), "--flat", "10", "--photons", "5000", "--seed", "3", "--json"]) == 0
    r = _json(capsys)
    assert REQUIRED <= set(r)
    assert r["engine"] == "kernel" and r["photons"] == 5000 and r["seed"] == 3
    assert 0 < r["efficiency"] < 1
    assert r["stderr"] == pytest.approx(np.sqrt(r["efficiency"] * (1 - r["efficiency"]) / 5000))


def test_trace_surface_both_engines_agree(tmp_path, capsys):
    design = write_design(tmp_path)
    surface = tmp_path / "surface.npz"
    save_surface(surface, random_smooth(2))
    results = {}
    for engine in ("kernel", "mesh"):
        assert main(["trace", str(design), "--surface", str(surface), "--engine", engine,
                     "--photons", "8000", "--json"]) == 0
        results[engine] = _json(capsys)
    a, b = results["kernel"], results["mesh"]
    assert abs(a["efficiency"] - b["efficiency"]) < 3 * np.hypot(a["stderr"], b["stderr"]) + 1e-12


def test_trace_mesh_file(tmp_path, capsys):
    design = write_design(tmp_path)
    stl = tmp_path / "part.stl"
    heightfield_mesh(random_smooth(2)).export(stl)
    assert main(["trace", str(design), "--mesh", str(stl), "--photons", "3000", "--json"]) == 0
    assert _json(capsys)["engine"] == "mesh"


def test_trace_human_summary(tmp_path, capsys):
    design = write_design(tmp_path)
    assert main(["trace", str(design), "--flat", "12", "--photons", "2000"]) == 0
    out = capsys.readouterr().out
    assert "efficiency" in out and "test-cell" in out


@pytest.mark.parametrize("case", ["nan", "above", "shape", "walls", "missing-array", "garbage", "absent"])
def test_bad_surface_is_exit_2(case, tmp_path, capsys):
    design = write_design(tmp_path)
    path = tmp_path / "surface.npz"
    hf = Heightfield.flat(100.0, 80.0, 10.0, 8, 8)
    if case == "nan":
        z = hf.z.copy(); z[3, 3] = np.nan
        np.savez(path, x=hf.x, y=hf.y, z=z)
    elif case == "above":
        np.savez(path, x=hf.x, y=hf.y, z=hf.z + 10)
    elif case == "shape":
        np.savez(path, x=hf.x, y=hf.y, z=hf.z[:, :5])
    elif case == "walls":
        np.savez(path, x=hf.x * 0.9, y=hf.y, z=hf.z)
    elif case == "missing-array":
        np.savez(path, x=hf.x, y=hf.y)
    elif case == "garbage":
        path.write_bytes(b"this is not a zip file")
    code = main(["trace", str(design), "--surface", str(path), "--photons", "100"])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and str(path) in err
    assert "Traceback" not in err


def test_bad_mesh_is_exit_2(tmp_path, capsys):
    design = write_design(tmp_path)
    junk = tmp_path / "junk.stl"
    junk.write_bytes(b"\x00" * 10)
    assert main(["trace", str(design), "--mesh", str(junk)]) == 2
    assert main(["trace", str(design), "--mesh", str(junk), "--engine", "kernel"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 2
