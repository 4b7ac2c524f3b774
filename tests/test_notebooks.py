"""Every notebook runs top to bottom at a small size, and is committed without outputs
(issue 8)."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from timeouts import scaled

NOTEBOOKS = Path(__file__).parents[1] / "notebooks"

# The sizes the suite runs each notebook at: the notebook's parameters cell, shrunk.
SMALL = {
    "quickstart.ipynb": "T = 2.0\nSEEDS = 3\nMASS_POINTS = 3\nTUNE_STEPS = 2\nTUNE_T = 0.5\n",
    "sensitivity.ipynb": (
        "T = 2.0\nPOP_POINTS = 3\nPOP_SEEDS = 1\nOAT_POINTS = 4\nOAT_SEEDS = 1\nN_SOBOL = 8\n"
    ),
    "reproduce_paper.ipynb": "SEEDS = 2\nVARIANTS = 'default'\nT = 6.0\n",
    "explore.ipynb": "T = 1.0\nSEEDS = 2\nAXIS_POINTS = 3\nMOVES = 2\n",
}


def execute(path: Path, overrides: str | None = None, timeout: float = 900):
    """Run a notebook in its own folder; ``overrides`` is placed right after the cell
    tagged ``parameters`` (as papermill does). Returns the executed notebook."""
    nb = nbformat.read(path, as_version=4)
    if overrides:
        i = next(i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", []))
        nb.cells.insert(i + 1, nbformat.v4.new_code_cell(overrides))
    client = NotebookClient(
        nb,
        timeout=scaled(timeout),
        startup_timeout=scaled(180),
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
    )
    client.execute()
    return nb


def test_every_notebook_is_listed():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(SMALL)


@pytest.mark.parametrize("name", sorted(SMALL))
def test_committed_without_outputs_and_with_a_parameters_cell(name):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(not c.outputs and c.execution_count is None for c in code), "strip the outputs"
    params = [c for c in code if "parameters" in c.metadata.get("tags", [])]
    assert len(params) == 1
    for line in SMALL[name].splitlines():  # the suite's sizes override names that exist
        assert line.split("=")[0].strip() in params[0].source, line


# Executing a notebook takes 30-50 s: every one runs with the slow tests, which CI runs too
# (the default suite stays under 10 minutes on 2 cores; the parameter check above stays).
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SMALL))
def test_notebook_runs_top_to_bottom(name):
    nb = execute(NOTEBOOKS / name, SMALL[name])
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors
    images = sum(
        1
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.outputs
        if "image/png" in o.get("data", {})
    )
    assert images >= 3, images  # every notebook shows its figures


WIDGET_STATE = "application/vnd.jupyter.widget-state+json"


@pytest.mark.slow
def test_the_explorer_notebook_saves_its_widgets_in_the_metadata():
    """The executed explorer notebook carries its widgets' state (sliders, pickers, the
    figures' images), as nbclient stores it, so a rendered copy can show them; and its
    timed moves compiled nothing."""
    nb = execute(NOTEBOOKS / "explore.ipynb", SMALL["explore.ipynb"])
    state = nb.metadata["widgets"][WIDGET_STATE]["state"]
    models = [m["state"] for m in state.values()]
    sliders = {m.get("description") for m in models if m.get("_model_name") == "FloatSliderModel"}
    assert {"k1", "k2", "phi", "eta"} <= sliders
    assert any(m.get("_model_name") == "FloatLogSliderModel" for m in models)  # mass_scale
    dropdowns = {m.get("description") for m in models if m.get("_model_name") == "DropdownModel"}
    assert dropdowns == {"controller", "scenario"}
    assert sum(m.get("_model_name") == "ImageModel" for m in models) == 4  # 2 apps x 2 figures
    out = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "0 traces and 0 compilations in 2 moves" in out


def test_the_sensitivity_notebook_links_to_the_explorer_from_each_section():
    nb = nbformat.read(NOTEBOOKS / "sensitivity.ipynb", as_version=4)
    sections = [c.source for c in nb.cells if c.cell_type == "markdown" and c.source[:3] == "## "]
    assert len(sections) == 3
    assert all("(explore.ipynb)" in s for s in sections)
