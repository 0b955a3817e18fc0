"""`pipeline optimize` through `main([...])`: outputs, overrides, exit 2 before writing."""

import json

import pytest

from pipeline.cli.main import main
from pipeline.ga import history

from ga_helpers import tiny_design


def test_optimize_writes_the_run_folder(tmp_path, capsys):
    design = tiny_design(tmp_path)
    out = tmp_path / "out"
    assert main(["optimize", str(design), "--out", str(out), "--optimizer", "ga", "--generations", "1",
                 "--population", "6", "--photons", "100", "--seed", "3", "--quiet"]) == 0
    assert {p.name for p in out.iterdir()} == {"surface.npz", "surface.json", "history.csv",
                                                "checkpoint.npz", "initial.npz"}
    meta = json.loads((out / "surface.json").read_text())
    assert meta["generation"] == 1 and meta["made_by"]["run_seed"] == 3
    assert meta["made_by"]["ga"]["population"] == 6
    assert [r["evaluations"] for r in history.read(out / "history.csv")] == [6, 12]
    assert capsys.readouterr().err == ""  # --quiet


def test_progress_bar_and_summary_line(tmp_path, capsys):
    design = tiny_design(tmp_path, evaluations=250, photons=100)
    assert main(["optimize", str(design), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "efficiency" in err and "fresh photons" in err


@pytest.mark.parametrize("args, needle", [
    (["--population", "0"], "--population: must be >= 2"),
    (["--generations", "-1"], "--generations: must be >= 0"),
    (["--photons", "0"], "--photons: must be >= 1"),
    (["--photons", "101"], "--photons"),  # does not split into 5 batches
    (["--workers", "0"], "--workers: must be >= 1"),
    (["--scheduler", "localhost"], "--scheduler"),
    (["--resume"], "no checkpoint"),
])
def test_invalid_settings_exit_2_before_writing(tmp_path, capsys, args, needle):
    design = tiny_design(tmp_path)
    out = tmp_path / "out"
    assert main(["optimize", str(design), "--out", str(out), "--quiet", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_invalid_design_exits_2_naming_file_and_key(tmp_path, capsys):
    design = tiny_design(tmp_path)
    design.write_text(design.read_text().replace("population = 12", "population = 0"))
    out = tmp_path / "out"
    assert main(["optimize", str(design), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(design) in err and "ga.population" in err
    assert not out.exists()
    design.write_text(design.read_text().replace("population = 0", "population = 12\nmutaton_rate = 1"))
    assert main(["optimize", str(design), "--out", str(out)]) == 2
    assert "ga.mutaton_rate: unknown key" in capsys.readouterr().err
    assert not out.exists()


def test_unreachable_scheduler_exits_2_before_writing(tmp_path, capsys, monkeypatch):
    import pipeline.ga.evaluate

    monkeypatch.setattr(pipeline.ga.evaluate, "CONNECT_TIMEOUT_S", 1.0)
    design = tiny_design(tmp_path)
    out = tmp_path / "out"
    assert main(["optimize", str(design), "--out", str(out), "--quiet",
                 "--scheduler", "tcp://127.0.0.1:9"]) == 2
    assert "--scheduler" in capsys.readouterr().err
    assert not out.exists()


def test_set_overrides_surface_and_ga_keys(tmp_path, capsys):
    design = tiny_design(tmp_path, generations=1, population=6, photons=100)
    out = tmp_path / "out"
    assert main(["optimize", str(design), "--out", str(out), "--quiet",
                 "--set", "surface.basis=legendre", "--set", "surface.modes=3",
                 "--set", "ga.initial='focused'", "--set", "ga.elite_pool=false"]) == 0
    made = json.loads((out / "surface.json").read_text())["made_by"]
    assert made["surface"]["basis"] == "legendre" and made["genes"] == 9
    assert made["ga"]["initial"] == "focused" and made["ga"]["elite_pool"] is False


@pytest.mark.parametrize("assign, needle", [
    ("ga.nope=1", "ga.nope: unknown key"),
    ("ga.elite_pool=3", "ga.elite_pool: must be true/false"),
    ("surface.modes=0", None),  # fine for fft
    ("gamodes", "expected surface.KEY=VALUE"),
])
def test_bad_set_exits_2_before_writing(tmp_path, capsys, assign, needle):
    design = tiny_design(tmp_path, generations=0, population=4, photons=100)
    out = tmp_path / "out"
    code = main(["optimize", str(design), "--out", str(out), "--quiet", "--set", assign])
    if needle is None:
        assert code == 0
        return
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not out.exists()
