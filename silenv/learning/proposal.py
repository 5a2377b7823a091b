"""The proposal network of issue 21: a CNN that predicts the correction bringing a model pose to the target's.

:class:`ProposalNet` reads the target silhouettes and the model's silhouettes at its current pose (stacked as
``2 * n_cameras`` channels) and that pose normalised to [-1, 1] by its bounds, and outputs the correction in
DOF steps (``(true - model) / steps``, the label of :class:`~silenv.learning.corrections.CorrectionStream`).
At inference it is iterated as in iterative error feedback (Carreira et al. 2016): render the model at the
estimate, predict, apply, repeat (:meth:`ProposalModel.refine`). The network never sees how far it is from
the truth other than through the silhouettes: a DOF the cameras cannot see is not corrected.

:func:`train_proposal` trains it on the stream (Adam, Huber loss, seeded) and writes a folder:

- ``proposal.pt``: the weights (a PyTorch ``state_dict``), written first;
- ``proposal.json``: scene, cameras, resolution, DOF names, the architecture, the training settings, the
  loss of every step and the held-out evaluation; written last, so a folder without it holds no network;
- ``learning_curve.csv`` and ``learning_curve.png``: the loss per step and its moving mean.

Nothing is written before the training ends: one stopped (Ctrl-C) or failed removes the folder it made, and leaves a
network it was to overwrite as it was.

The held-out evaluation perturbs poses of ``random`` motions with the evaluation seeds 0, 1, ... (the stream
trains on seeds from :data:`~silenv.learning.corrections.TRAINING_SEEDS` up) and reports the mean absolute
correction error in steps before any prediction, after one iteration and after ``iterations``.
:func:`load_proposal` refuses a folder trained on another scene, cameras, resolution or DOFs than the run's.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from silenv.core.checks import is_finite_number, whole
from silenv.core.exceptions import InputError, OptionError
from silenv.core.limits import check_memory
from silenv.core.version import __version__
from silenv.input.sequences import DEFAULT_FPS, random_trajectory
from silenv.learning.anchor import AnchorModel, PoseNet, net_from_settings
from silenv.learning.corrections import CorrectionBatch, CorrectionStream, check_scales, perturbation, spread_per_dof
from silenv.learning.network_folder import (
    CURVE_WINDOW,
    NETWORK_FILES,
    PROPOSAL_FILES,
    TrainedNetwork,
    check_loss,
    learning_curve,
    network_training,
    save_network,
    training_renderer,
)
from silenv.rendering import Renderer
from silenv.tracking.tracker import RunView

__all__ = ["ProposalNet", "ProposalModel", "ProposalResult", "PROPOSAL_FILES", "NETWORK_FILES", "train_proposal",
           "load_proposal", "check_proposal_folder", "LearnedGuess", "shipped_networks", "network_folder", "SHIPPED",
           "held_out_pairs", "batch_on_dofs", "evaluate_proposal", "check_proposal_fits", "network_files",
           "network_search"]

SHIPPED = Path(__file__).parent / "networks"  # the networks that come with the package, one folder each
_EVAL_FRAMES = 200  # frames of each held-back random motion the evaluation draws poses from


class ProposalNet(nn.Module):
    """Silhouette pair ``(B, 2C, H, W)`` and normalised pose ``(B, n_dof)`` -> correction ``(B, n_dof)`` in steps.

    3x3 convolutions of stride 2 (four halve 80x60 to 5x4) and an adaptive average pool to ``grid`` keep the
    positions of the silhouettes' parts, which a global pool would lose; any resolution gives the same
    number of features, but weights trained at one resolution do not carry to another.
    """

    def __init__(self, n_cameras: int, n_dof: int, channels: Sequence[int] = (16, 32, 64, 64),
                 grid: Sequence[int] = (4, 5), hidden: int = 256):
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 2 * n_cameras
        for c_out in channels:
            layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.ReLU()]
            c_in = c_out
        layers += [nn.AdaptiveAvgPool2d(tuple(grid)), nn.Flatten()]
        self.cnn = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Linear(c_in * grid[0] * grid[1] + n_dof, hidden), nn.ReLU(),
                                  nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, n_dof))

    def forward(self, images: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.cnn(images), pose], dim=1))


class ProposalModel:
    """A :class:`ProposalNet` with the pose space it was trained on: predicts corrections from silhouettes."""

    def __init__(self, net: ProposalNet, renderer: Renderer, settings: dict[str, Any]):
        self.net, self.renderer, self.settings = net.eval(), renderer, settings
        space = renderer.scene.pose_space  # normalised by the scene's own bounds, which real input does not widen
        self._lower, self._span = space.scene_lower, np.maximum(space.scene_upper - space.scene_lower, 1e-12)

    @property
    def iterations(self) -> int:
        """Iterations of error feedback the network was trained and evaluated with."""
        return int(self.settings["training"]["iterations"])

    def _inputs(self, target: np.ndarray, model: np.ndarray, pose: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        images = np.concatenate([target, model], axis=1).astype(np.float32)
        normalised = (2.0 * (pose - self._lower) / self._span - 1.0).astype(np.float32)
        return torch.from_numpy(images), torch.from_numpy(normalised)

    def predict(self, target: np.ndarray, model: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """Corrections ``(B, n_dof)`` in steps for silhouettes ``(B, C, H, W)`` (bool) at model poses ``(B, n_dof)``."""
        with torch.no_grad():
            return self.net(*self._inputs(target, model, pose)).numpy().astype(np.float64)

    def apply(self, pose: np.ndarray, correction: np.ndarray) -> np.ndarray:
        """``pose`` moved by ``correction`` steps, clipped into the bounds."""
        space = self.renderer.scene.pose_space
        return space.clip(pose + correction * space.steps)

    @property
    def dofs(self) -> np.ndarray:
        """The indices of the DOFs the network was trained to correct (all, unless trained with ``dofs``)."""
        names = self.settings["training"].get("dofs")
        space = self.renderer.scene.pose_space
        return np.arange(space.n_dof) if names is None else np.array([space.index(n) for n in names])

    def first_guess(self, target: np.ndarray, model: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """One proposal for the initialisation (a :class:`silenv.tracking.initialise.FirstGuess`): ``pose``
        with the DOFs the network corrects (:attr:`dofs`) moved by its correction, from the target's and the
        model's silhouettes ``(n_cameras, H, W)``."""
        pose = np.asarray(pose, dtype=np.float64)
        correction = self.predict(target[None], model[None], pose[None])[0]
        moved = pose.copy()
        moved[self.dofs] = self.apply(pose[None], correction[None])[0][self.dofs]
        return moved

    def refine(self, target: np.ndarray, pose: np.ndarray, iterations: int) -> list[np.ndarray]:
        """Iterative error feedback on a batch: the estimates ``(B, n_dof)`` after each of ``iterations`` rounds
        (each renders the model at the current estimate with the model's own renderer, outside any budget)."""
        estimates, estimate = [], np.asarray(pose, dtype=np.float64)
        for _ in range(iterations):
            estimate = self.apply(estimate, self.predict(target, self.renderer.render(estimate), estimate))
            estimates.append(estimate)
        return estimates

    def save(self, folder: str | Path) -> None:
        """Write ``proposal.pt`` then ``proposal.json`` into ``folder`` (which must exist)."""
        save_network(folder, self.net.state_dict(), self.settings)


def shipped_networks() -> list[str]:
    """The names of the networks that come with the package (:data:`SHIPPED`), each usable as ``learned:NAME``."""
    return sorted(p.name for p in SHIPPED.iterdir() if (p / "proposal.json").is_file()) if SHIPPED.is_dir() else []


def network_folder(folder: str | Path) -> Path:
    """The folder a ``learned:`` setting names: ``folder`` where it exists, else the shipped network of that name,
    else ``folder`` as given (which then holds no network)."""
    path = Path(folder)
    if not path.exists() and str(folder) in shipped_networks():
        return SHIPPED / str(folder)
    return path


def network_search(folder: str | Path) -> tuple[str, str | None] | None:
    """The search (name, preset) the network in ``folder`` (or shipped under that name) names for ``learned:`` to
    run after it, where it names one (a pose network does); None where it names none or cannot be read (whose
    refusal is :func:`check_proposal_folder`'s)."""
    path = network_folder(folder) / "proposal.json"
    try:
        settings = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(settings, dict) or "search" not in settings:
        return None
    search = settings["search"]
    if not (isinstance(search, list) and len(search) == 2 and isinstance(search[0], str)
            and (search[1] is None or isinstance(search[1], str))):
        raise InputError(f"cannot read {path} as a network's description: its search must be [OPTIMIZER, PRESET or "
                         f"null], got {search!r}; train again with --overwrite, or name the search after an @")
    return search[0], search[1]


def network_files(folder: str | Path) -> list[Path]:
    """The files the network a ``learned:`` setting names is loaded from (:func:`network_folder`; present or not),
    for the sweeps that repeat a run when they change."""
    path = network_folder(folder)
    return [path / name for name in NETWORK_FILES]


def _hidden_hint(folder: str | Path) -> str:
    """Where ``folder`` exists and is named like a shipped network, what to write to use that one instead."""
    name = Path(folder).name
    if name not in shipped_networks() or not Path(folder).exists() or network_folder(folder) == SHIPPED / name:
        return ""  # (run settings hold such a folder absolute: only its last part tells)
    return (f"; if you meant the shipped network {name}, a {'folder' if Path(folder).is_dir() else 'file'} of that "
            f"name where the setting is read is taken before it: rename it, or name the shipped one by its path, "
            f"learned:{SHIPPED / name}")


def check_proposal_folder(folder: str | Path) -> Path:
    """The ``proposal.json`` of the network in ``folder`` (or shipped under that name); InputError where there is
    none."""
    path = network_folder(folder) / "proposal.json"
    if not path.is_file():
        raise InputError(f"{folder} holds no proposal network (no proposal.json); train one with silenv train "
                         f"--algo proposal (or --algo pose) --out {folder}, or name a shipped one "
                         f"({', '.join(shipped_networks())}){_hidden_hint(folder)}")
    if not (path.parent / "proposal.pt").is_file():
        raise InputError(f"{folder} holds proposal.json but not the network's weights (proposal.pt); train again with "
                         f"silenv train --algo proposal (or pose) --out {folder} --overwrite{_hidden_hint(folder)}")
    return path


class LearnedGuess:
    """The ``learned`` first-guess plug-in (entry point group ``silenv.init_guesses``) of ``init_guess`` and
    ``recovery_guess: learned:FOLDER``: the network in ``FOLDER`` (or shipped under that name;
    :func:`load_proposal`, for runs seen like ``renderer``) proposing from the silhouettes, a
    :class:`~silenv.tracking.initialise.FirstGuess` (:meth:`ProposalModel.first_guess`)."""

    def __init__(self, renderer: Renderer, folder: str):
        self.model = load_proposal(folder, renderer)

    def __call__(self, target: np.ndarray, model: np.ndarray, pose: np.ndarray) -> np.ndarray:
        return self.model.first_guess(target, model, pose)

    @staticmethod
    def check(folder: str, seen: RunView | None = None) -> None:
        """InputError where ``folder`` holds no network and no shipped one has that name; OptionError where it was
        trained on another view than ``seen``'s (before any run)."""
        check_proposal_fits(folder, seen)

    @staticmethod
    def shipped() -> list[str]:
        """The names of the networks that ship with the package (:func:`shipped_networks`)."""
        return shipped_networks()

    @staticmethod
    def inputs(folder: str) -> list[Path]:
        """The network's files (:func:`network_files`), whose contents a sweep's runs depend on."""
        return network_files(folder)


_VIEW_KEYS = {"scene": "scene", "cameras": "cameras", "resolution": "resolution", "dof_names": "DOFs"}


def _read_settings(path: Path) -> dict[str, Any]:
    """A ``proposal.json``; InputError where it cannot be read as one."""
    try:
        settings = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read {path} as a proposal network's description: {exc!r}") from None
    missing = [k for k in ("architecture", *_VIEW_KEYS) if k not in settings] if isinstance(settings, dict) else []
    if not isinstance(settings, dict) or missing:
        raise InputError(f"cannot read {path} as a proposal network's description: "
                         f"{'no ' + ', '.join(missing) if missing else 'not a JSON object'}")
    return settings


def _refuse_other_views(folder: Path, settings: dict[str, Any], seen: RunView) -> None:
    """OptionError, naming both, where the network was trained on another scene, cameras, resolution or DOFs than
    ``seen``'s."""
    given = seen.describe()
    for key, what in _VIEW_KEYS.items():
        if settings[key] != given[key]:
            raise OptionError(f"the network in {folder} was trained on {what} {settings[key]}; this run has "
                              f"{given[key]}: track with the {what} it was trained on, or train another"
                              f"{_hidden_hint(folder)}")


def check_proposal_fits(folder: str | Path, seen: RunView | None) -> None:
    """InputError where ``folder`` holds no network (:func:`check_proposal_folder`); OptionError where it was
    trained on another view than ``seen``'s (a sweep's check before its runs; None: not known yet)."""
    path = check_proposal_folder(folder)
    if seen is not None:
        _refuse_other_views(path.parent, _read_settings(path), seen)


def _check_anchor_settings(anchor: Any, dof_names: list[str]) -> None:
    """ValueError, naming the field, for a pose network's ``anchor`` settings that cannot anchor a search."""
    if not isinstance(anchor, dict):
        raise ValueError(f"its anchor must be an object, got {anchor!r}")
    dofs, weight, tail = anchor["dofs"], anchor["weight"], anchor.get("tail")
    if not isinstance(dofs, list) or not dofs or any(n not in dof_names for n in dofs):
        raise ValueError(f"its anchor's dofs must name one or more of its DOFs, got {dofs!r}")
    if not is_finite_number(weight) or weight <= 0:
        raise ValueError(f"its anchor's weight must be a positive number, got {weight!r}")
    if not (tail is None or (is_finite_number(tail) and tail > 0)):
        raise ValueError(f"its anchor's tail must be a positive number or null (a Gaussian), got {tail!r}")


def load_proposal(folder: str | Path, renderer: Renderer) -> ProposalModel | AnchorModel:
    """The network saved in ``folder`` by :func:`train_proposal`, for a run seen like ``renderer``.

    InputError for a folder that holds no network; OptionError for one trained on another scene, other
    cameras, resolution or DOFs, naming both.
    """
    path = check_proposal_folder(folder)
    folder = path.parent
    settings = _read_settings(path)
    _refuse_other_views(folder, settings, RunView.of(renderer))
    try:
        arch = settings["architecture"]
        if arch["class"] not in ("ProposalNet", "PoseNet"):
            raise ValueError(f"its architecture class is {arch['class']!r}, not ProposalNet or PoseNet")
        anchoring = arch["class"] == "PoseNet"
        net: nn.Module = net_from_settings(settings) if anchoring else ProposalNet(
            len(settings["cameras"]), len(settings["dof_names"]), arch["channels"], arch["grid"], arch["hidden"])
        if anchoring:
            _check_anchor_settings(settings["anchor"], settings["dof_names"])
    except KeyError as exc:
        raise InputError(f"cannot read {path} as a network's description: it has no {exc}") from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"cannot read {path} as a network's description: {exc}") from None
    try:
        net.load_state_dict(torch.load(folder / "proposal.pt", map_location="cpu", weights_only=True))
    except (OSError, RuntimeError, EOFError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"cannot load {folder / 'proposal.pt'}: the weights do not fit the architecture in "
                         f"proposal.json, or the file is damaged ({first}); train again with --overwrite") from None
    if anchoring:
        assert isinstance(net, PoseNet)
        return AnchorModel(net, renderer, settings)
    assert isinstance(net, ProposalNet)
    return ProposalModel(net, renderer, settings)


# --- data -----------------------------------------------------------------------------------------------
def batch_on_dofs(stream: CorrectionStream, dofs: Sequence[int]) -> CorrectionBatch:
    """A stream batch with only ``dofs`` perturbed: the stream's true poses and targets, its perturbation kept on
    those DOFs and undone on the others (the model is rendered again: a second renderer call)."""
    batch = stream.next_batch()
    model = batch.true_pose.copy()
    model[:, dofs] = batch.model_pose[:, dofs]
    steps = stream.renderer.scene.pose_space.steps
    correction = ((batch.true_pose - model) / steps).astype(np.float32)
    return CorrectionBatch(batch.target, stream.renderer.render(model), batch.true_pose, model, correction)


def held_out_pairs(renderer: Renderer, n: int, spread: float | Sequence[float], dofs: Sequence[int] | None = None,
                   seeds: int = 4, fps: float = DEFAULT_FPS, scales: Sequence[float] | None = None) -> CorrectionBatch:
    """``n`` pairs from ``random`` motions of the evaluation seeds ``0 .. seeds - 1`` (never trained on),
    perturbed as the stream perturbs (:func:`~silenv.learning.corrections.perturbation`: Gaussian noise of
    ``spread`` steps, rows scaled within ``scales``; on ``dofs`` only when given), drawn from seed 0."""
    space = renderer.scene.pose_space
    rng = np.random.default_rng(0)
    pool = np.concatenate([random_trajectory(renderer.scene, _EVAL_FRAMES, fps, seed=s) for s in range(seeds)])
    true = pool[rng.integers(0, len(pool), n)]
    noise = perturbation(rng, spread_per_dof(space, spread), n, check_scales(scales)) * space.steps
    if dofs is not None:
        mask = np.zeros(space.n_dof, dtype=bool)
        mask[list(dofs)] = True
        noise[:, ~mask] = 0.0
    model = space.clip(true + noise)
    images = renderer.render(np.concatenate([true, model]))
    return CorrectionBatch(images[:n], images[n:], true, model, ((true - model) / space.steps).astype(np.float32))


def evaluate_proposal(proposal: ProposalModel, pairs: CorrectionBatch, iterations: int,
                      dofs: Sequence[int] | None = None) -> dict[str, float]:
    """Mean absolute correction error in steps (over ``dofs``, default every DOF) before any prediction
    (``before``), after one iteration (``after_1``) and after ``iterations`` (``after_k``)."""
    steps = proposal.renderer.scene.pose_space.steps
    columns = slice(None) if dofs is None else list(dofs)

    def error(pose: np.ndarray) -> float:
        return float(np.abs((pairs.true_pose - pose) / steps)[:, columns].mean())

    estimates = proposal.refine(pairs.target, pairs.model_pose, iterations)
    return {"before": error(pairs.model_pose), "after_1": error(estimates[0]), "after_k": error(estimates[-1]),
            "iterations": iterations, "pairs": len(pairs)}


# --- training -------------------------------------------------------------------------------------------
class ProposalResult(TrainedNetwork):
    """What :func:`train_proposal` wrote and measured; ``proposal`` is its network."""

    @property
    def proposal(self) -> ProposalModel:
        return self.model


def train_proposal(out: str | Path, scene: str = "hand", cameras: int | str | list[str] = 2,
                   resolution: str = "80x60", steps: int = 2000, batch: int = 64,
                   spread: float | Sequence[float] = 2.0, scales: Sequence[float] | None = None,
                   learning_rate: float = 1e-3, iterations: int = 3, motion: str = "random",
                   dofs: Sequence[str] | None = None, root_steps: int = 0, eval_pairs: int = 512, seed: int = 0,
                   threads: int | None = None, backend: str = "auto", progress: bool = True,
                   overwrite: bool = False) -> ProposalResult:
    """Train a :class:`ProposalNet` for ``steps`` batches of the correction stream and write ``out``.

    ``spread``: the perturbation in steps, one number or one per level of the parameter tree from the root
    (:func:`~silenv.learning.corrections.spread_per_dof`); ``scales`` ``[low, high]`` scales each pair's
    perturbation by a factor drawn log-uniformly between them (:func:`~silenv.learning.corrections.perturbation`),
    and the held-out pairs are drawn alike. ``dofs`` (names) perturbs only those DOFs (a one-DOF
    correction, for tests and studies); the held-out error is then over those DOFs. ``root_steps``: the first
    that many batches perturb the root level of the parameter tree alone (a curriculum down the tree, as the greedy
    search descends it): trained on every DOF from the start, the network barely learns the root's rotations,
    which it confuses with many small moves of the limbs (README "Learned proposals"). ``threads``: PyTorch's and
    the renderer's threads (default: :func:`~silenv.core.threads.default_threads`, the cores this process may use;
    their waits do not spin, :mod:`silenv.learning`). The learning
    rate decays by cosine to a tenth over the steps.
    """
    steps, batch, iterations = whole(steps, "steps", 1), whole(batch, "batch", 1), whole(iterations, "iterations", 1)
    eval_pairs, seed = whole(eval_pairs, "eval_pairs", 1), whole(seed, "seed", 0)
    root_steps = whole(root_steps, "root_steps", 0)
    if root_steps >= steps:
        raise OptionError(f"root_steps ({root_steps}) must be fewer than steps ({steps}): the batches after them train "
                          "every DOF")
    if root_steps and dofs is not None:
        raise OptionError("root_steps perturbs the root level alone first, dofs only the DOFs named: give one or the "
                          "other")
    if not is_finite_number(learning_rate) or learning_rate <= 0:
        raise OptionError(f"learning_rate must be a positive number, got {learning_rate!r}")
    renderer, n_threads = training_renderer(scene, cameras, resolution, backend, threads)
    space = renderer.scene.pose_space
    picked: list[int] | None = None
    if dofs is not None:
        unknown = [d for d in dofs if d not in space.names]
        if unknown or not dofs:
            raise OptionError(f"dofs must name DOFs of scene {scene!r} ({', '.join(space.names)}); got {list(dofs)}")
        picked = [list(space.names).index(d) for d in dofs]
    n_cam, height, width = renderer.image_shape
    per_pair = 2.0 * n_cam * height * width * (1 + 4)  # two silhouettes, and their float32 copies for the network
    check_memory(f"a batch of {batch:,} pairs", 2.0 * batch * per_pair, "train with a smaller batch")
    check_memory(f"{eval_pairs:,} held-out pairs", 2.0 * eval_pairs * per_pair, "hold out fewer pairs (eval_pairs)")
    stream = CorrectionStream(renderer, motion=motion, batch=batch, spread=spread, scales=scales, seed=seed)
    with network_training(out, overwrite, seed, n_threads) as folder:
        channels, grid, hidden = [16, 32, 64, 64], [4, 5], 256
        net = ProposalNet(len(renderer.rig), space.n_dof, channels, grid, hidden)
        settings: dict[str, Any] = {
            **RunView.of(renderer).describe(), "n_dof": space.n_dof,
            "architecture": {"class": "ProposalNet", "channels": channels, "grid": grid, "hidden": hidden},
            "training": {"steps": steps, "batch": batch,
                         "spread": list(spread) if isinstance(spread, (list, tuple)) else spread,
                         "scales": None if stream.scales is None else list(stream.scales),
                         "learning_rate": learning_rate, "root_steps": root_steps,
                         "iterations": iterations, "motion": motion, "dofs": None if dofs is None else list(dofs),
                         "seed": seed, "threads": n_threads, "backend": renderer.name, "loss": "huber",
                         "optimizer": "adam", "schedule": "cosine to 0.1"},
            "silenv_version": __version__, "torch_version": torch.__version__,
        }
        proposal = ProposalModel(net, renderer, settings)
        optimiser = torch.optim.Adam(net.parameters(), lr=learning_rate)
        schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, steps, eta_min=learning_rate / 10)
        loss_fn = nn.HuberLoss(delta=1.0)
        losses: list[float] = []
        data_seconds = 0.0
        bar = tqdm(total=steps, desc=f"proposal {scene}", unit="step", disable=not progress)
        start = time.perf_counter()
        net.train()
        root = list(space.levels[0])
        for step in range(steps):
            t0 = time.perf_counter()
            perturbed = root if step < root_steps else picked
            pairs = stream.next_batch() if perturbed is None else batch_on_dofs(stream, perturbed)
            data_seconds += time.perf_counter() - t0
            images, pose = proposal._inputs(pairs.target, pairs.model, pairs.model_pose)
            loss = loss_fn(net(images, pose), torch.from_numpy(pairs.correction))
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            losses.append(loss.item())
            check_loss(losses[-1], step, learning_rate)
            bar.update(1)
            bar.set_postfix(loss=f"{np.mean(losses[-CURVE_WINDOW:]):.4f}")
        seconds = time.perf_counter() - start
        bar.close()
        net.eval()
        held_out = held_out_pairs(renderer, eval_pairs, spread, picked, scales=scales)
        evaluation = evaluate_proposal(proposal, held_out, iterations, picked)
    settings.update(training_seconds=seconds, pairs_per_second=steps * batch / seconds,
                    data_seconds=data_seconds, evaluation=evaluation, losses=losses)
    files = {name.replace(".", "_"): folder / name for name in PROPOSAL_FILES}
    learning_curve(losses, files["learning_curve_csv"], files["learning_curve_png"],
                    f"proposal network, {scene}, {len(renderer.rig)} camera(s) at {renderer.width}x{renderer.height}")
    proposal.save(folder)
    return ProposalResult(folder, proposal, files, settings)
