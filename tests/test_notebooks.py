"""Both notebooks run end to end on smoke runs, in a kernel of this interpreter, and are saved without outputs."""

import json
import sys
from pathlib import Path

import ipykernel  # noqa: F401  (the kernel the notebooks run in; a dev dependency, never skipped)
import nbclient
import nbformat
import pytest

from swarm_ppo.learn.train import train
from tests.test_train import SMOKE, compose_config

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory):
    """Two seeds of a smoke exp1 run (checkpoints and metrics), so the curves notebook draws a CI band."""
    runs = [tmp_path_factory.mktemp(f"seed{seed}") for seed in (0, 1)]
    for seed, run in enumerate(runs):
        train(compose_config("experiment=exp1", *SMOKE, "logger.tensorboard=false", f"seed={seed}"), run)
    return runs


@pytest.fixture
def kernel(tmp_path, monkeypatch):
    """A kernel named python3 that runs this interpreter (the venv's), whatever kernels are installed;
    a fresh clone needs no `ipykernel install` step."""
    from jupyter_client.kernelspec import KernelSpecManager

    spec = tmp_path / "jupyter" / "kernels" / "python3"
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "Python 3 (swarm_ppo tests)", "language": "python"}))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))  # searched before the user's and system kernels
    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path / "runtime"))
    assert KernelSpecManager().get_kernel_spec("python3").argv[0] == sys.executable
    return "python3"


def execute(name: str, kernel_name: str):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(not c.outputs and c.execution_count is None for c in code), f"{name}: clear outputs before saving"
    nb.cells.append(nbformat.v4.new_code_cell("import sys; print(sys.executable)"))
    nbclient.NotebookClient(nb, kernel_name=kernel_name, timeout=180,
                            resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    assert nb.cells[-1].outputs[0]["text"].strip() == sys.executable
    return [out for c in code for out in c.outputs]


def images(outputs, kind):
    return sum(kind in out.get("data", {}) for out in outputs)


def test_curves_notebook(smoke_runs, kernel, monkeypatch):
    monkeypatch.setenv("SWARM_RUN_DIRS", ":".join(map(str, smoke_runs)))
    monkeypatch.setenv("SWARM_COMPARE", f"both={smoke_runs[0]}:{smoke_runs[1]};one={smoke_runs[1]}")
    outputs = execute("curves.ipynb", kernel)
    assert images(outputs, "image/png") == 5  # Figs. 2, 3, 4, the aggregate figure and the comparison
    table = next(out["data"]["text/markdown"] for out in outputs if "text/markdown" in out.get("data", {}))
    assert "n=2 runs" in table and "| reached_all_rate |" in table
    assert any("2 run(s)" in out.get("text", "") for out in outputs)
    assert any("both: 2 run(s), one: 1 run(s)" in out.get("text", "") for out in outputs)


def test_trajectories_notebook(smoke_runs, kernel, monkeypatch):
    monkeypatch.setenv("SWARM_RUN_DIR", str(smoke_runs[0]))
    outputs = execute("trajectories.ipynb", kernel)
    assert images(outputs, "image/png") == 2 and images(outputs, "image/gif") == 1
    assert any("2 particles" in out.get("text", "") for out in outputs)
