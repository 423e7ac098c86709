"""The notebooks: real ``.ipynb`` files, kept in git without outputs, that run top to bottom
in a Jupyter kernel (nbclient), from the notebooks folder as Jupyter runs them."""

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))


def test_there_are_the_notebooks():
    assert {p.stem for p in NOTEBOOKS} >= {"van_der_pol_tour", "results_tour"}


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebooks_are_kept_without_outputs(notebook):
    nb = nbformat.read(notebook, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, notebook.name


def _execute(notebook: Path, env: dict[str, str]) -> nbformat.NotebookNode:
    nb = nbformat.read(notebook, as_version=4)
    previous = dict(os.environ)
    os.environ.update(env)  # the kernel inherits this process's environment
    try:
        NotebookClient(
            nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": NOTEBOOK_DIR}}
        ).execute()
    finally:
        os.environ.clear()
        os.environ.update(previous)
    return nb


def _outputs(nb: nbformat.NotebookNode, output_type: str) -> list:
    cells = [c for c in nb.cells if c.cell_type == "code"]
    return [o for c in cells for o in c.outputs if o.output_type == output_type]


def test_the_results_tour_reads_the_committed_results():
    nb = _execute(NOTEBOOK_DIR / "results_tour.ipynb", {"MLFLOW_DISABLE_TELEMETRY": "true"})
    assert not _outputs(nb, "error")
    images = [o for o in _outputs(nb, "display_data") if "image/png" in o.data]
    assert len(images) == 5  # Figs. 1-5
    text = "".join(o.text for o in _outputs(nb, "stream"))
    assert "trials in ../experiments/burgers" in text


@pytest.mark.slow
def test_the_van_der_pol_tour_runs_top_to_bottom(tmp_path):
    env = {"QRLAB_NOTEBOOK_OUT": str(tmp_path), "MLFLOW_DISABLE_TELEMETRY": "true"}
    nb = _execute(NOTEBOOK_DIR / "van_der_pol_tour.ipynb", env)
    assert not _outputs(nb, "error")
    assert (tmp_path / "van_der_pol_phase_plane.png").exists()
    shown = _outputs(nb, "execute_result") + _outputs(nb, "display_data")
    images = [o for o in shown if "image/png" in o.data]
    assert len(images) == 1, [o.data.get("text/plain") for o in shown]  # the figure, not its repr
