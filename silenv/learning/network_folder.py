"""The folder a network's training writes (a proposal network, :mod:`silenv.learning.proposal`, or a pose network,
:mod:`silenv.learning.anchor`): its file names, the refusals before a training writes into one, and its learning
curve; and PyTorch's threads for a block (:func:`torch_threads`). Free of PyTorch at import, so that the RL training
(:mod:`silenv.learning.training`) can refuse a network's folder without loading it."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from silenv.core.checks import whole
from silenv.core.exceptions import OptionError, OutputError
from silenv.core.threads import default_threads
from silenv.learning.evaluation import POLICY_FILES
from silenv.model.scene import load_scene
from silenv.output.files import atomic_path, prepare_run_folder, remove_if_made_empty, to_json, write_text_atomic
from silenv.rendering import Renderer, backend_takes, make_renderer, resolve_backend

__all__ = ["NETWORK_FILES", "PROPOSAL_FILES", "CURVE_WINDOW", "prepare_network_folder", "learning_curve",
           "training_renderer", "network_training", "save_network", "TrainedNetwork", "check_loss", "torch_threads"]

NETWORK_FILES = ("proposal.json", "proposal.pt")  # what a network is loaded from: its description, its weights
PROPOSAL_FILES = (*NETWORK_FILES, "learning_curve.csv", "learning_curve.png")
CURVE_WINDOW = 50  # steps in the learning curve's moving mean


def prepare_network_folder(out: str | Path, overwrite: bool) -> Path:
    """``out``, created; refused if it holds a network, unless ``overwrite`` (its files are then replaced as the new
    network is written), and if it holds an RL policy even with ``overwrite``. The rest (an empty name, a file, no
    permission, a tracking run in it) is :func:`~silenv.output.files.prepare_run_folder`'s, as for the RL
    trainings."""
    path = Path(out)
    if str(out).strip() and path.is_dir() and os.access(path, os.R_OK | os.X_OK):
        names = sorted(p.name for p in path.iterdir())
        present, policy = [n for n in names if n in PROPOSAL_FILES], [n for n in names if n in POLICY_FILES]
        if policy:  # --overwrite replaces a network, not an RL policy: the folder would then hold both
            raise OutputError(f"--out {path} holds an RL policy ({', '.join(policy)}); give another folder for the "
                              "network")
        if present and not overwrite:
            what = "a network" if "proposal.json" in present else "a training's files"
            raise OutputError(f"--out {path} already holds {what} ({', '.join(present)}); give another "
                              "folder, or --overwrite to replace it")
    return prepare_run_folder(out, overwrite=overwrite)


def learning_curve(losses: list[float], csv_path: Path, png_path: Path, title: str,
                   ylabel: str = "Huber loss (DOF steps)", yscale: str = "log") -> None:
    """Write the loss of every step and its moving mean (:data:`CURVE_WINDOW`) as CSV and as a figure."""
    from matplotlib.figure import Figure

    loss = np.asarray(losses)
    mean = np.convolve(loss, np.ones(CURVE_WINDOW), "full")[: len(loss)] / np.minimum(
        np.arange(1, len(loss) + 1), CURVE_WINDOW)
    with atomic_path(csv_path) as temp:
        temp.write_text("step,loss,loss_mean\n" + "".join(f"{i + 1},{a:.6g},{b:.6g}\n"
                                                          for i, (a, b) in enumerate(zip(loss, mean, strict=True))))
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    steps = np.arange(1, len(loss) + 1)
    ax.plot(steps, loss, color="tab:blue", alpha=0.25, label="batch")
    ax.plot(steps, mean, color="tab:blue", label=f"mean of the last {CURVE_WINDOW}")
    ax.set(xlabel="training step", ylabel=ylabel, yscale=yscale, title=title)
    ax.legend(loc="best")
    with atomic_path(png_path) as temp:
        fig.savefig(temp, dpi=100)


def training_renderer(scene: str, cameras: int | str | list[str], resolution: str, backend: str,
                      threads: int | None) -> tuple[Renderer, int]:
    """The renderer a network trains on, and the threads it and PyTorch use (``threads``, checked, or
    :func:`~silenv.core.threads.default_threads`: the cores this process may use)."""
    n_threads = default_threads() if threads is None else whole(threads, "threads", 1)
    world = load_scene(scene, cameras=cameras)
    takes_threads = backend_takes(resolve_backend(world, backend), "threads")
    return make_renderer(world, backend, resolution, **({"threads": n_threads} if takes_threads else {})), n_threads


@contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """PyTorch on ``threads`` threads until the block ends, then on its own number again."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@contextmanager
def network_training(out: str | Path, overwrite: bool, seed: int, threads: int) -> Iterator[Path]:
    """The folder a training writes (:func:`prepare_network_folder`), with PyTorch seeded with ``seed`` and on
    ``threads`` threads until the block ends (then its own again); a block that fails or is stopped removes the folder
    if it made it and left it empty (nothing is written before a training ends)."""
    import torch

    existed = Path(out).exists()
    folder = prepare_network_folder(out, overwrite)
    torch.manual_seed(seed)
    with torch_threads(threads):
        try:
            yield folder
        except BaseException:
            remove_if_made_empty(folder, existed)
            raise


def check_loss(loss: float, step: int, learning_rate: float) -> None:
    """OptionError where a training's loss is no longer a finite number (it diverged): nothing is written then."""
    if not np.isfinite(loss):
        raise OptionError(f"the training diverged: its loss is {loss} at step {step + 1}; train with a smaller "
                          f"learning_rate (it was {learning_rate:g})")


def save_network(folder: str | Path, weights: dict[str, Any], settings: dict[str, Any]) -> None:
    """Write ``proposal.pt`` (``weights``, a PyTorch ``state_dict``) then ``proposal.json`` (``settings``) into
    ``folder``, which must exist: a folder without the description holds no network."""
    import torch

    folder = Path(folder)
    with atomic_path(folder / "proposal.pt") as temp:
        torch.save(weights, temp)
    write_text_atomic(folder / "proposal.json", to_json(settings) + "\n")


@dataclass
class TrainedNetwork:
    """What a network's training wrote (``files``, by name: ``proposal_json``, ``learning_curve_png``...) and
    measured (``settings``, the content of ``proposal.json``), and the network (``model``)."""

    out: Path
    model: Any
    files: dict[str, Path]
    settings: dict[str, Any]

    @property
    def evaluation(self) -> dict[str, Any]:
        """The held-out evaluation the training printed."""
        return dict(self.settings["evaluation"])
