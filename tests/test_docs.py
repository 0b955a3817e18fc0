"""The documentation that is generated from code matches the code."""

from pathlib import Path

from pipeline.design_doc import render

ROOT = Path(__file__).resolve().parents[1]


def test_design_file_reference_is_current():
    committed = (ROOT / "docs" / "design-file.md").read_text()
    assert committed == render(), "regenerate: python -m pipeline.design_doc > docs/design-file.md"


def test_readme_quick_start_and_ci_use_the_same_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "## Quick start" in readme
    assert "python -m pytest -q" in readme and "python -m pytest -q" in ci

