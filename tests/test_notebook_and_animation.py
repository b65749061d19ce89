"""The per-UAV notebook runs at smoke size; animations have the episode's frames."""

from __future__ import annotations

import shutil
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from uav_marl import make_config
from uav_marl.animate import episode_frames, write_animation
from uav_marl.cli import main
from uav_marl.controllers import make_controller

NOTEBOOK = Path(__file__).parent.parent / "notebooks" / "per_uav_analysis.ipynb"


def test_notebook_is_committed_without_outputs():
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    for cell in notebook.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None


@pytest.mark.slow
def test_notebook_executes_at_smoke_size(tmp_path):
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    [parameters] = [c for c in notebook.cells if "parameters" in c.metadata.get("tags", [])]
    parameters.source = parameters.source.replace('WORK_DIR = "notebook-runs"', f'WORK_DIR = "{tmp_path}"')
    client = NotebookClient(notebook, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for c in notebook.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 5
    text = "".join(o.get("data", {}).get("text/markdown", "") for o in outputs)
    assert "TD3's UAVs stay on average" in text and "eval-b" in text


def test_animate_gif_has_one_frame_per_step(tmp_path):
    config = make_config()
    frames = episode_frames(make_controller("hover_oracle", config), config, "eval-b", steps=12)
    assert len(frames) == 13 and frames[0].ndim == 3 and frames[0].shape[2] == 3
    out = write_animation(frames, tmp_path / "episode.gif", fps=5)
    from PIL import Image

    with Image.open(out) as gif:
        assert gif.n_frames == 13 and gif.size == (frames[0].shape[1], frames[0].shape[0])


def test_animate_cli_and_mp4(tmp_path, capsys):
    assert main(["animate", "static", "--steps", "3", "--out", str(tmp_path / "a.gif")]) == 0
    assert (tmp_path / "a.gif").is_file()
    mp4 = tmp_path / "a.mp4"
    if shutil.which("ffmpeg"):
        assert main(["animate", "static", "--steps", "3", "--out", str(mp4)]) == 0
        assert mp4.stat().st_size > 0
    else:
        assert main(["animate", "static", "--steps", "3", "--out", str(mp4)]) == 2
        assert "needs ffmpeg" in capsys.readouterr().err
