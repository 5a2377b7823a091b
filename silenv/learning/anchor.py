"""A network of the absolute pose from the target silhouettes alone, used as a soft anchor of the search.

:class:`PoseNet` reads a frame's target silhouettes, each cut to a window centred on its centroid
(:func:`centred`: the shape without its place in the image, which the network then need not learn at every
place), and their :func:`moments` (the place and extent), and gives each DOF a mean and a spread (a Gaussian,
trained by its likelihood): as Sharp et al. (2015) re-initialise a tracker every frame, it has no drift to
inherit. :class:`AnchorModel` turns its guess for a frame into an
:class:`~silenv.tracking.objective.Anchor` over the DOFs of the parameter tree's first ``levels`` levels (the
root and trunk of the body): the objective then ranks each pose by its error plus ``weight * sum(((x - mean) /
spread) ** 2)``, so the silhouettes can overrule the guess, and a search of any kind is pulled towards it.
``learned:FOLDER`` tracks with such a network as it does with a proposal network (no rounds of error
feedback; the anchor, then the search), through both doors.

:func:`train_anchor` renders the poses of ``motions`` body or hand ``random`` motions (seeds from
:data:`TRAINING_MOTIONS` up, 120 frames each) once, trains on them (Adam with a one-cycle schedule, the first
tenth of the batches by squared error to settle the means, then the Gaussian likelihood, seeded) and writes the
folder a proposal network's training writes (``proposal.pt``, ``proposal.json``, ``learning_curve.csv``/``.png``;
the architecture's class tells the two apart), with the held-out error per DOF in steps on 10 motions from
:data:`HELD_OUT_MOTIONS` up beside the motions' own spread about the default pose.
"""

from __future__ import annotations

import time
import warnings
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from silenv.core.checks import is_finite_number, is_flag, is_whole, whole
from silenv.core.exceptions import OptionError, SilenvWarning
from silenv.core.limits import check_memory
from silenv.core.version import __version__
from silenv.input.sequences import random_trajectory
from silenv.learning.network_folder import (
    PROPOSAL_FILES,
    TrainedNetwork,
    check_loss,
    learning_curve,
    network_training,
    save_network,
    torch_threads,
    training_renderer,
)
from silenv.model.pose_space import PoseSpace
from silenv.model.scene import Scene
from silenv.rendering import Renderer, parse_resolution
from silenv.tracking.objective import Anchor
from silenv.tracking.tracker import RunView

__all__ = ["PoseNet", "AnchorModel", "moments", "centred", "crop_window", "train_anchor", "motion_poses",
           "TRAINING_MOTIONS", "HELD_OUT_MOTIONS", "MOTION_FRAMES", "default_search"]

TRAINING_MOTIONS, HELD_OUT_MOTIONS = 2_000_000, 3_000_000  # first seeds of the random motions trained and held out
MOTION_FRAMES = 120  # frames of each training motion
_WINDOW_MOTIONS = 25  # the training motions whose silhouettes size the crop window
_HELD_OUT = (10, 60)  # held-out motions and their frames
MOMENTS = 6  # per silhouette: area, centroid x and y, spread x and y, covariance
_MOMENT_SCALE = np.array([10.0, 4.0, 4.0, 8.0, 8.0, 30.0], dtype=np.float32)  # each about unit size on the body
_LOG_VAR = (-8.0, 4.0)  # the log-variance's range, in units of a tenth of a DOF's span: keeps the likelihood finite


def moments(masks: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """``(B, C * 6)`` float32 for masks ``(B, C, H, W)``: per camera the silhouette's area (a share of the image),
    its centroid (x, y from -0.5 to 0.5 across the image, 0 at its centre), its spreads (standard deviations) and
    its xy covariance in those units; an empty silhouette gives zeros. Taken ``chunk`` masks at a time (the float
    copies of a whole training set would not fit in memory)."""
    if len(masks) > chunk:
        return np.concatenate([moments(masks[i:i + chunk], chunk) for i in range(0, len(masks), chunk)])
    _, _, h, w = masks.shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    x, y = (x + 0.5) / w - 0.5, (y + 0.5) / h - 0.5
    m = masks.astype(np.float32)
    area = m.sum(axis=(2, 3))
    n = np.maximum(area, 1.0)
    cx, cy = (m * x).sum(axis=(2, 3)) / n, (m * y).sum(axis=(2, 3)) / n
    sxx = np.maximum((m * x * x).sum(axis=(2, 3)) / n - cx * cx, 0.0)
    syy = np.maximum((m * y * y).sum(axis=(2, 3)) / n - cy * cy, 0.0)
    sxy = np.where(area > 0, (m * x * y).sum(axis=(2, 3)) / n - cx * cy, 0.0)
    out = np.stack([area / (h * w), cx, cy, np.sqrt(sxx), np.sqrt(syy), sxy], axis=2)  # (B, C, 6)
    return out.reshape(len(masks), -1).astype(np.float32)


def crop_window(masks: np.ndarray, share: float = 0.999) -> tuple[int, int]:
    """The window ``(height, width)`` that holds ``masks``' silhouettes ``(B, C, H, W)`` about their (rounded)
    centroids: twice the largest extent above, below, left or right of the centroid that ``share`` of the
    silhouettes keep within, rounded up to a multiple of 8 and at most the image (the body's 3 cameras at 80x60:
    56x48, where the image is 60x80)."""
    _, _, h, w = masks.shape
    flat = masks.reshape(-1, h, w)
    flat = flat[flat.any(axis=(1, 2))]
    if not len(flat):
        return h, w
    cy, cx = _centroids(flat)
    rows, cols = np.asarray(flat.any(axis=2)), np.asarray(flat.any(axis=1))
    top, bottom = rows.argmax(axis=1), h - 1 - rows[:, ::-1].argmax(axis=1)
    left, right = cols.argmax(axis=1), w - 1 - cols[:, ::-1].argmax(axis=1)
    half_h = np.quantile(np.maximum(cy - top, bottom - cy + 1), share)
    half_w = np.quantile(np.maximum(cx - left, right - cx + 1), share)
    return (min(h, int(8 * np.ceil(2 * half_h / 8))), min(w, int(8 * np.ceil(2 * half_w / 8))))


def _centroids(flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each silhouette's centroid ``(N, H, W)`` -> rows and columns ``(N,)``, rounded (0 for an empty one)."""
    _, h, w = flat.shape
    area = np.maximum(flat.sum(axis=(1, 2)), 1)
    cy = flat.sum(axis=2) @ np.arange(h, dtype=np.float64) / area
    cx = flat.sum(axis=1) @ np.arange(w, dtype=np.float64) / area
    return np.rint(cy).astype(np.int64), np.rint(cx).astype(np.int64)


def centred(masks: np.ndarray, window: tuple[int, int] | list[int], chunk: int = 4096) -> np.ndarray:
    """``(B, C, h, w)`` bool for masks ``(B, C, H, W)``: each silhouette in a window of ``window`` (``h, w``) centred
    on its rounded centroid (row ``h // 2``, column ``w // 2``), empty where the window leaves the image or the
    silhouette does not fit; an empty silhouette gives an empty window. Taken ``chunk`` silhouettes at a time."""
    b, c, height, width = masks.shape
    h, w = int(window[0]), int(window[1])
    flat = np.asarray(masks, dtype=bool).reshape(b * c, height, width)
    out = np.empty((b * c, h, w), dtype=bool)
    for start in range(0, len(flat), chunk):
        part = flat[start:start + chunk]
        padded = np.zeros((len(part), height + h, width + w), dtype=bool)
        padded[:, h // 2:h // 2 + height, w // 2:w // 2 + width] = part
        cy, cx = _centroids(part)
        windows = np.lib.stride_tricks.sliding_window_view(padded, (h, w), axis=(1, 2))
        out[start:start + len(part)] = windows[np.arange(len(part)), cy, cx]
    return out.reshape(b, c, h, w)


class PoseNet(nn.Module):
    """Target silhouettes ``(B, C, H, W)`` (:func:`centred`, for the networks trained now) and their :func:`moments`
    -> each DOF's mean and log-variance, in units of a tenth of the DOF's span about the default pose (``(B, n_dof)``
    each).

    Four 3x3 convolutions of stride 2 and an average pool to ``grid`` keep where the parts are; the moments give
    the head the silhouettes' place and extent in a few numbers, which the convolutions learn slowly.
    """

    moment_scale: torch.Tensor  # a buffer: the moments' scales, tiled over the cameras

    def __init__(self, n_cameras: int, n_dof: int, channels: list[int] | tuple[int, ...] = (32, 64, 128, 128),
                 grid: list[int] | tuple[int, int] = (4, 5), hidden: int = 512):
        super().__init__()
        layers: list[nn.Module] = []
        c_in = n_cameras
        for c_out in channels:
            layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.ReLU()]
            c_in = c_out
        self.cnn = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(tuple(grid)), nn.Flatten())
        self.head = nn.Sequential(nn.Linear(c_in * grid[0] * grid[1] + MOMENTS * n_cameras, hidden), nn.ReLU(),
                                  nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 2 * n_dof))
        self.register_buffer("moment_scale", torch.from_numpy(np.tile(_MOMENT_SCALE, n_cameras)))
        self.n_dof = n_dof

    def forward(self, masks: torch.Tensor, shape: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.head(torch.cat([self.cnn(masks), shape * self.moment_scale], dim=1))
        return out[:, :self.n_dof], out[:, self.n_dof:].clamp(*_LOG_VAR)


class AnchorModel:
    """A trained :class:`PoseNet` for runs seen like ``renderer``'s, with the settings it was saved with.

    ``settings["anchor"]`` holds the anchored DOFs' names and the anchor's weight (see the module).
    """

    # no rounds before the search: setting the anchored DOFs to the guess first tracked worse (29.7 mm against the
    # anchor alone's 25.9, README "Learned proposals")
    iterations = 0

    def __init__(self, net: PoseNet, renderer: Renderer, settings: dict[str, Any]):
        self.net, self.renderer, self.settings = net.eval(), renderer, settings
        self.space = renderer.scene.pose_space
        # random motions move each DOF by about a tenth of its span: the network's units
        self._scale = 0.1 * (self.space.scene_upper - self.space.scene_lower)
        self._default = self.space.default.copy()
        self.dofs = np.array([self.space.index(n) for n in settings["anchor"]["dofs"]], dtype=int)
        self.weight = float(settings["anchor"]["weight"])
        window = settings["architecture"].get("window")  # None: the whole images (trained with crop false)
        self.window: tuple[int, int] | None = None if window is None else (int(window[0]), int(window[1]))
        tail = settings["anchor"].get("tail")
        self.tail = np.inf if tail is None else float(tail)  # (None: a Gaussian anchor; JSON has no infinity)

    def labels(self, poses: np.ndarray) -> np.ndarray:
        """What the network learns for ``poses``: their offsets from the default pose in its units."""
        return ((poses - self._default) / self._scale).astype(np.float32)

    def guess(self, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each DOF's guess and spread ``(B, n_dof)`` for target silhouettes ``(B, C, H, W)``, on one PyTorch
        thread for a single frame (more would only wait)."""
        masks = np.asarray(masks, dtype=bool)
        shape = moments(masks)
        if self.window is not None:
            masks = centred(masks, self.window)
        with torch_threads(1) if len(masks) == 1 else nullcontext(), torch.no_grad():
            mean, log_var = self.net(torch.from_numpy(masks.astype(np.float32)), torch.from_numpy(shape))
        guess = mean.numpy().astype(np.float64) * self._scale + self._default
        return guess, np.exp(0.5 * log_var.numpy().astype(np.float64)) * self._scale

    def anchor(self, target: np.ndarray) -> Anchor | None:
        """The anchor of a frame whose target silhouettes are ``target`` ``(n_cameras, H, W)``: the guess and spread
        of the anchored DOFs (an infinite spread, so no pull, on the others), with the trained weight. None where a
        camera's silhouette is empty: the network never saw such a view (its guess then moves by up to 24 steps
        while its spread barely widens), so the frame is left to the silhouettes."""
        target = np.asarray(target, dtype=bool)
        if not target.any(axis=(1, 2)).all():
            return None
        guess, spread = self.guess(target[None])
        out = np.full(self.space.n_dof, np.inf)
        out[self.dofs] = spread[0, self.dofs]
        return Anchor(self.space.clip(guess)[0], out, self.weight, self.tail)

    def first_guess(self, target: np.ndarray, model: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """One proposal for the initialisation and loss recovery (a
        :class:`~silenv.tracking.initialise.FirstGuess`): ``pose`` with the anchored DOFs at the network's guess
        (``model``, the silhouettes at ``pose``, is not needed)."""
        moved = np.array(pose, dtype=np.float64)
        guess, _ = self.guess(np.asarray(target)[None])
        moved[self.dofs] = guess[0, self.dofs]
        return self.space.clip(moved[None])[0]

    def held_out_error(self, masks: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """Mean absolute error per DOF, in steps, of the guesses for ``masks`` of ``poses``."""
        guesses = np.concatenate([self.guess(masks[i:i + 512])[0] for i in range(0, len(masks), 512)])
        return (np.abs(guesses - poses) / self.space.steps).mean(axis=0)

    def save(self, folder: str | Path) -> None:
        """Write ``proposal.pt`` (the weights in half precision, which loading widens again: half the size, for the
        networks that ship; :func:`train_anchor` rounds them so before its evaluation) then ``proposal.json`` into
        ``folder`` (which must exist)."""
        weights = {k: v.half() if v.is_floating_point() else v for k, v in self.net.state_dict().items()}
        save_network(folder, weights, self.settings)


def default_search(space: PoseSpace, anchored: np.ndarray) -> tuple[str, str | None]:
    """``learned:``'s search after a pose network when none is named, as its training records it: the greedy search
    probing the leaf chains at once (its ``chains`` preset) where the anchor holds no DOF of a leaf chain (the
    body's root and trunk), else its default preset (the anchor's cost is in no chain's pixels, by which ``chains``
    judges a leaf DOF's moves; and on the hand ``chains`` tracked no better, README "Learned proposals"). On the
    body, ``chains`` after the anchor tracked at 23.4 mm against 25.0 with the default preset on 20 development
    motions (seeds 100-119)."""
    leaves = np.concatenate([space.chains[c] for c in space.leaf_chains])
    return ("hierarchical-greedy", None if np.isin(anchored, leaves).any() else "chains")


def net_from_settings(settings: dict[str, Any]) -> PoseNet:
    """A :class:`PoseNet` of the architecture ``settings`` (a ``proposal.json``) describe; KeyError, TypeError or
    ValueError where they do not (a window that is not ``[height, width]`` within the images of its
    ``resolution``)."""
    arch = settings["architecture"]
    window = arch.get("window")
    if window is not None and not (isinstance(window, list) and len(window) == 2
                                   and all(is_whole(v) and v >= 1 for v in window)):
        raise ValueError(f"its architecture's window must be null or [height, width] in pixels, got {window!r}")
    width, height = parse_resolution(settings["resolution"])
    if window is not None and (window[0] > height or window[1] > width):
        raise ValueError(f"its architecture's window, {window[0]}x{window[1]} pixels, is larger than the images, "
                         f"{height}x{width}")
    return PoseNet(len(settings["cameras"]), len(settings["dof_names"]), arch["channels"], arch["grid"],
                   arch["hidden"])


def _training_inputs(renderer: Renderer, poses: np.ndarray, window: tuple[int, int] | None,
                     chunk: int = 12_000) -> tuple[np.ndarray, np.ndarray]:
    """The silhouettes of ``poses`` (:func:`centred` in ``window``, unless None) and their :func:`moments`, rendered
    ``chunk`` poses at a time (the whole images of a training set need not fit in memory at once)."""
    masks, shape = [], []
    for start in range(0, len(poses), chunk):
        rendered = renderer.render(poses[start:start + chunk])
        shape.append(moments(rendered))
        masks.append(rendered if window is None else centred(rendered, window))
    return np.concatenate(masks), np.concatenate(shape)


def motion_poses(scene: Scene, first_seed: int, motions: int, frames: int = MOTION_FRAMES) -> np.ndarray:
    """The poses of ``motions`` ``random`` motions from seed ``first_seed`` on, ``(motions * frames, n_dof)``."""
    return np.concatenate([random_trajectory(scene, frames, seed=s) for s in range(first_seed, first_seed + motions)])


def train_anchor(out: str | Path, scene: str = "hand", cameras: int | str | list[str] = 2,
                 resolution: str = "80x60", steps: int = 2500, batch: int = 128, motions: int = 1000,
                 levels: int = 2, weight: float = 3.0, tail: float = 4.0, learning_rate: float = 1e-3,
                 crop: bool = True, seed: int = 0, threads: int | None = None, backend: str = "auto",
                 progress: bool = True, overwrite: bool = False) -> TrainedNetwork:
    """Train a :class:`PoseNet` for ``steps`` batches of ``batch`` poses of ``motions`` random motions, and write
    ``out`` (see the module). ``levels``: the anchored DOFs are those of the parameter tree's first ``levels``
    levels; ``weight``: the anchor's weight, in pixels per squared spread; ``tail``: its
    :class:`~silenv.tracking.objective.Anchor`'s tail (4: the pull fades beyond about two spreads; on real captures
    a Gaussian's pulled the body off where the network's guess was wrong). ``crop``: the network reads each
    silhouette :func:`centred` in the :func:`crop_window` of the first :data:`_WINDOW_MOTIONS` motions (false: the
    whole images; on the body's 3 cameras at 80x60 the window is 56x48, and it learned the anchored DOFs to 1.50
    steps held out in 2,500 batches against 1.78 with the whole images, in half the time). ``threads``: PyTorch's
    and the renderer's (default: :func:`~silenv.core.threads.default_threads`)."""
    steps, batch, motions = whole(steps, "steps", 1), whole(batch, "batch", 1), whole(motions, "motions", 1)
    levels, seed = whole(levels, "levels", 1), whole(seed, "seed", 0)
    for name, value in (("weight", weight), ("learning_rate", learning_rate)):
        if not is_finite_number(value) or value <= 0:
            raise OptionError(f"{name} must be a positive number, got {value!r}")
    if not (is_finite_number(tail) or tail == float("inf")) or tail <= 0:
        raise OptionError(f"tail must be a positive number, or inf for a Gaussian anchor, got {tail!r}")
    renderer, n_threads = training_renderer(scene, cameras, resolution, backend, threads)
    space = renderer.scene.pose_space
    if levels > len(space.levels):
        raise OptionError(f"levels must be from 1 to {len(space.levels)} (the levels of scene {scene!r}'s parameter "
                          f"tree), got {levels}")
    if not is_flag(crop):
        raise OptionError(f"crop must be true or false, got {crop!r}")
    n_cam, height, width = renderer.image_shape
    window = crop_window(renderer.render(motion_poses(renderer.scene, TRAINING_MOTIONS, _WINDOW_MOTIONS))) \
        if crop else None
    seen_h, seen_w = window or (height, width)
    check_memory(f"the silhouettes of {motions:,} motions of {MOTION_FRAMES} frames",
                 float(motions) * MOTION_FRAMES * n_cam * seen_h * seen_w, "train on fewer motions")
    check_memory(f"a batch of {batch:,} poses", float(batch) * n_cam * seen_h * seen_w * (1 + 4),
                 "train with a smaller batch")  # its silhouettes, and their float32 copies
    with network_training(out, overwrite, seed, n_threads) as folder:
        # four convolutions of stride 2: the grid is what they leave of the window
        channels, grid, hidden = [32, 64, 128, 128], [-(-seen_h // 16), -(-seen_w // 16)], 512
        anchored = [space.names[d] for level in space.levels[:levels] for d in level]
        settings: dict[str, Any] = {
            **RunView.of(renderer).describe(), "n_dof": space.n_dof,
            "architecture": {"class": "PoseNet", "channels": channels, "grid": grid, "hidden": hidden,
                             "window": None if window is None else list(window)},
            "anchor": {"dofs": anchored, "weight": float(weight), "tail": None if tail == float("inf") else float(tail),
                       "levels": levels},
            "search": list(default_search(space, np.array([space.index(n) for n in anchored], dtype=int))),
            "training": {"steps": steps, "batch": batch, "motions": motions, "motion_frames": MOTION_FRAMES,
                         "first_motion_seed": TRAINING_MOTIONS, "learning_rate": learning_rate, "seed": seed,
                         "threads": n_threads, "backend": renderer.name, "iterations": 0, "crop": crop,
                         "loss": "squared error for the first tenth, then the Gaussian negative log-likelihood",
                         "optimizer": "adam", "schedule": "one cycle"},
            "silenv_version": __version__, "torch_version": torch.__version__,
        }
        net = PoseNet(n_cam, space.n_dof, channels, grid, hidden)
        model = AnchorModel(net, renderer, settings)
        start = time.perf_counter()
        poses = motion_poses(renderer.scene, TRAINING_MOTIONS, motions)
        masks, shape = _training_inputs(renderer, poses, window)
        labels = model.labels(poses)
        data_seconds = time.perf_counter() - start
        optimiser = torch.optim.Adam(net.parameters(), learning_rate)
        schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, learning_rate, total_steps=steps)
        rng, losses = np.random.default_rng(seed), []
        bar = tqdm(total=steps, desc=f"pose {scene}", unit="step", disable=not progress)
        net.train()
        for step in range(steps):
            rows = rng.integers(0, len(poses), batch)
            mean, log_var = net(torch.from_numpy(masks[rows].astype(np.float32)), torch.from_numpy(shape[rows]))
            squared = (torch.from_numpy(labels[rows]) - mean) ** 2
            loss = squared.mean() if step < steps // 10 else (0.5 * (torch.exp(-log_var) * squared + log_var)).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            losses.append(loss.item())
            check_loss(losses[-1], step, learning_rate)
            bar.update(1)
        bar.close()
        seconds = time.perf_counter() - start
        net.eval()
        with torch.no_grad():  # as saved (half precision), so that the evaluation is of the weights that ship
            for tensor in net.state_dict().values():
                if tensor.is_floating_point():
                    tensor.copy_(tensor.half())
        held_poses = motion_poses(renderer.scene, HELD_OUT_MOTIONS, *_HELD_OUT)
        error = model.held_out_error(renderer.render(held_poses), held_poses)
        own = (np.abs(held_poses - space.default) / space.steps).mean(axis=0)
    if not np.isfinite(error).all() or error[model.dofs].mean() > own[model.dofs].mean():
        warnings.warn(f"the pose network in {folder} guesses the anchored DOFs worse than the default pose does, held "
                      f"out ({error[model.dofs].mean():.3g} steps against {own[model.dofs].mean():.3g}): it will pull "
                      "the search off; train longer, on more motions or with a smaller learning_rate", SilenvWarning,
                      stacklevel=2)
    evaluation = {"motions": _HELD_OUT[0], "frames": _HELD_OUT[1], "first_motion_seed": HELD_OUT_MOTIONS,
                  "error_steps": dict(zip(space.names, error.round(4).tolist(), strict=True)),
                  "motion_spread_steps": dict(zip(space.names, own.round(4).tolist(), strict=True)),
                  "anchored_error_steps": float(error[model.dofs].mean()),
                  "anchored_motion_spread_steps": float(own[model.dofs].mean())}
    settings.update(training_seconds=seconds, data_seconds=data_seconds, evaluation=evaluation, losses=losses)
    files = {name.replace(".", "_"): folder / name for name in PROPOSAL_FILES}
    learning_curve(losses, files["learning_curve_csv"], files["learning_curve_png"],
                   f"pose network, {scene}, {n_cam} camera(s) at {renderer.width}x{renderer.height}",
                   "loss (squared error, then Gaussian NLL)", "linear")
    model.save(folder)
    return TrainedNetwork(folder, model, files, settings)
