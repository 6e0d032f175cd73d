"""Every script in examples/ runs (fast versions in the default run, full ones under slow), so
the examples never rot. They run in this process (``runpy``), sharing imports and the
planner's scenario cache, headless, writing into a temporary folder."""

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(p.name for p in EXAMPLES.glob("[0-9][0-9]_*.py"))


def _run(name, tmp_path, monkeypatch, fast: bool):
    monkeypatch.setenv("TACTER_EXAMPLES_OUT", str(tmp_path))
    monkeypatch.setenv("TACTER_EXAMPLES_FAST", "1" if fast else "0")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.setattr(sys, "argv", [name])
    sys.modules.pop("_common", None)          # re-read the fast switch
    runpy.run_path(str(EXAMPLES / name), run_name="__main__")
    import matplotlib.pyplot as plt

    plt.close("all")


def test_there_are_four_to_six_examples_and_the_readme_links_them():
    assert 4 <= len(SCRIPTS) <= 6, SCRIPTS
    readme = (EXAMPLES.parent / "README.md").read_text()
    for name in SCRIPTS:
        assert f"examples/{name}" in readme, f"README does not link {name}"


@pytest.mark.parametrize("name", SCRIPTS)
def test_example_fast(name, tmp_path, monkeypatch, capsys):
    _run(name, tmp_path, monkeypatch, fast=True)
    assert capsys.readouterr().out.strip()


@pytest.mark.slow
@pytest.mark.parametrize("name", SCRIPTS)
def test_example_full(name, tmp_path, monkeypatch, capsys):
    _run(name, tmp_path, monkeypatch, fast=False)
    assert capsys.readouterr().out.strip()
