"""examples/tour.ipynb runs from top to bottom (needs the `[notebook]` extra)."""

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat", reason="the [notebook] extra is not installed "
                                                  "(pip install -e '.[notebook]')")
nbclient = pytest.importorskip("nbclient", reason="the [notebook] extra is not installed")
pytest.importorskip("ipykernel", reason="the [notebook] extra is not installed")

TOUR = Path(__file__).resolve().parents[1] / "examples" / "tour.ipynb"


def test_the_tour_runs_and_shows_graph_schema_run_and_figures(tmp_path, monkeypatch):
    monkeypatch.setenv("DRAKE_ALLOW_NETWORK", "meshcat")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(TOUR, as_version=4)
    assert len(nb.cells) <= 12  # a few cells
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    mimes = [m for o in outputs if o.output_type == "display_data" for m in o.data]
    assert "image/svg+xml" in mimes and mimes.count("image/png") >= 2
    assert "SEARCHTRACK" in text and "MMI reward" in text
    assert "Hart (2009)" in text and "novel-surprise" in text
