"""A network that guesses the body's absolute pose from the target silhouettes alone, used as a soft anchor of the
greedy search: the one use of a network that tracks the body better than the greedy search (README, "Learned
proposals", what makes the body harder). A study, not shipped: it does not reach issue 21's 0.7x.

1. Trains (``--batches`` of ``--batch``, Adam with a one-cycle schedule, seeded) a CNN over the 3 cameras' 80x60
   target silhouettes, with each silhouette's area, centroid and second moments (:func:`moments`) fed to its
   head, that gives each DOF a mean and a spread by a Gaussian likelihood (the first tenth of the batches by
   squared error, to settle the means first). Its poses are those of ``--motions`` body ``random`` motions
   (seeds 2,000,000 up, 120 frames each), rendered once before training. Held out (motions 3,000,000 up) it
   prints each DOF's mean absolute error in steps beside the motions' own (the default pose's).
2. Tracks body ``random`` motions (seeds 10-19, 60 frames, 60 renders per frame) with the greedy search ranking
   poses by their pixel error plus ``weight * sum(((x - guess) / spread) ** 2)`` over the root and trunk (the
   network's guess and spread for the frame's target; ``track_knowing``'s anchor in ``body_compensation.py``), and
   prints the joint error and IoU by weight (weight 0 is the greedy search itself).

Run: ``.venv/bin/python experiments/body_pose_anchor.py`` (about 10 minutes idle with 2 threads on this machine, 20
beside other work; most of it training; ``--save FILE`` keeps the weights, ``--load FILE`` skips training).
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path
from types import ModuleType

import numpy as np
import torch
from torch import nn

import silenv
from silenv.input.sequences import random_trajectory
from silenv.tracking.metrics import joint_errors_mm


def _sibling(name: str) -> ModuleType:
    """The experiment script ``name`` beside this one, loaded by its path (nothing added to ``sys.path``)."""
    spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().parent / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_COMPENSATION = _sibling("body_compensation")  # its anchored greedy tracking
GROUPS, track_knowing = _COMPENSATION.GROUPS, _COMPENSATION.track_knowing
Anchor = _COMPENSATION.Anchor

TRAIN_SEEDS, HELD_OUT_SEEDS = 2_000_000, 3_000_000
MOMENTS = 6  # per silhouette: area, centroid x and y, spread x and y, covariance
_MOMENT_SCALE = np.array([10.0, 4.0, 4.0, 8.0, 8.0, 30.0], dtype=np.float32)  # each about unit size on the body


def moments(masks: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """``(B, C * 6)`` float32 for masks ``(B, C, H, W)``: per camera the silhouette's area (a share of the image),
    its centroid (x, y from -0.5 to 0.5 across the image, 0 at its centre), its spreads (standard deviations) and
    its xy covariance in those units; an empty silhouette gives zeros. Taken ``chunk`` masks at a time."""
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


class PoseNet(nn.Module):
    """Target silhouettes ``(B, C, H, W)`` and their :func:`moments` -> each DOF's mean and log-variance,
    in units of a tenth of the DOF's span (``(B, n_dof)`` each)."""

    def __init__(self, n_cameras: int, n_dof: int, channels: tuple[int, ...] = (32, 64, 128, 128),
                 hidden: int = 512):
        super().__init__()
        layers: list[nn.Module] = []
        c_in = n_cameras
        for c_out in channels:
            layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.ReLU()]
            c_in = c_out
        self.cnn = nn.Sequential(*layers, nn.AdaptiveAvgPool2d((4, 5)), nn.Flatten())
        self.head = nn.Sequential(nn.Linear(c_in * 20 + MOMENTS * n_cameras, hidden), nn.ReLU(),
                                  nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 2 * n_dof))
        self.register_buffer("moment_scale", torch.from_numpy(np.tile(_MOMENT_SCALE, n_cameras)))
        self.n_dof = n_dof

    def forward(self, masks: torch.Tensor, shape: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.head(torch.cat([self.cnn(masks), shape * self.moment_scale], dim=1))
        return out[:, :self.n_dof], out[:, self.n_dof:].clamp(-8.0, 4.0)


class PoseGuess:
    """A trained :class:`PoseNet` for ``renderer``'s scene: guesses and spreads in the pose space's units."""

    def __init__(self, net: PoseNet, renderer: silenv.Renderer):
        self.net, self.space = net.eval(), renderer.scene.pose_space
        self.scale = 0.1 * self.space.span  # random motions move each DOF by about this much

    def targets(self, poses: np.ndarray) -> np.ndarray:
        """What the network learns for ``poses``: their offsets from the default pose in its units."""
        return ((poses - self.space.default) / self.scale).astype(np.float32)

    def __call__(self, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Guesses and spreads ``(B, n_dof)`` for target silhouettes ``(B, C, H, W)``."""
        with torch.no_grad():
            mean, log_var = self.net(torch.from_numpy(masks.astype(np.float32)), torch.from_numpy(moments(masks)))
        guess = mean.numpy().astype(np.float64) * self.scale + self.space.default
        return guess, np.exp(0.5 * log_var.numpy().astype(np.float64)) * self.scale

    def anchor(self, sequence: silenv.TargetSequence, dofs: list[int]) -> Anchor:
        """The guess and spread of ``dofs`` for each frame's target (no spread, so no anchor, elsewhere)."""
        def anchor(frame: int) -> tuple[np.ndarray, np.ndarray]:
            guess, spread = self(sequence.target(frame)[None])
            out = np.full(self.space.n_dof, np.inf)
            out[dofs] = spread[0, dofs]
            return guess[0], out
        return anchor


def motion_poses(scene: silenv.Scene, first_seed: int, motions: int, frames: int = 120) -> np.ndarray:
    """The poses of ``motions`` body ``random`` motions from seed ``first_seed`` on, ``(motions * frames, n_dof)``."""
    return np.concatenate([random_trajectory(scene, frames, seed=s) for s in range(first_seed, first_seed + motions)])


def held_out_error(guess: PoseGuess, masks: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Mean absolute error per DOF, in steps, of ``guess`` on ``masks`` of ``poses``."""
    return (np.abs(guess(masks)[0] - poses) / guess.space.steps).mean(axis=0)


def train(renderer: silenv.Renderer, motions: int, batches: int, batch: int, seed: int = 0,
          report: int = 500) -> PoseGuess:
    """Train a :class:`PoseNet` on ``motions`` training motions (see the module docstring); prints the held-out
    mean error in steps every ``report`` batches."""
    torch.manual_seed(seed)
    space = renderer.scene.pose_space
    guess = PoseGuess(PoseNet(renderer.image_shape[0], space.n_dof), renderer)
    poses = motion_poses(renderer.scene, TRAIN_SEEDS, motions)
    masks = renderer.render(poses)
    shape, labels = moments(masks), guess.targets(poses)
    held_poses = motion_poses(renderer.scene, HELD_OUT_SEEDS, 10, 60)
    held_masks = renderer.render(held_poses)
    net = guess.net.train()
    optimiser = torch.optim.Adam(net.parameters(), 1e-3)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, 1e-3, total_steps=batches)
    rng, start = np.random.default_rng(seed), time.perf_counter()
    for step in range(batches):
        rows = rng.integers(0, len(poses), batch)
        mean, log_var = net(torch.from_numpy(masks[rows].astype(np.float32)), torch.from_numpy(shape[rows]))
        truth = torch.from_numpy(labels[rows])
        squared = (truth - mean) ** 2
        loss = squared.mean() if step < batches // 10 else (0.5 * (torch.exp(-log_var) * squared + log_var)).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
        if report and ((step + 1) % report == 0 or step + 1 == batches):
            net.eval()
            error = held_out_error(guess, held_masks, held_poses)
            net.train()
            print(f"  batch {step + 1}: held-out error {error.mean():.2f} steps (root {error[:6].mean():.2f}), "
                  f"{time.perf_counter() - start:.0f} s", flush=True)
    net.eval()
    return guess


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--motions", type=int, default=1000, help="training motions, 120 frames each (default 1000)")
    parser.add_argument("--batches", type=int, default=2500, help="training batches (default 2500)")
    parser.add_argument("--batch", type=int, default=128, help="poses a batch (default 128)")
    parser.add_argument("--threads", type=int, default=2, help="PyTorch threads (default 2)")
    parser.add_argument("--seeds", type=int, default=10, help="random motions tracked, seeds 10 up (default 10)")
    parser.add_argument("--save", type=Path, help="write the trained weights to this file")
    parser.add_argument("--load", type=Path, help="read weights from this file instead of training")
    args = parser.parse_args()
    for name in ("motions", "batches", "batch", "threads", "seeds"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    torch.set_num_threads(args.threads)
    renderer = silenv.make_renderer(silenv.load_scene("body", cameras=3), resolution=(80, 60), threads=1)
    scene, space = renderer.scene, renderer.scene.pose_space
    if args.load is not None:
        guess = PoseGuess(PoseNet(renderer.image_shape[0], space.n_dof), renderer)
        guess.net.load_state_dict(torch.load(args.load))
    else:
        print(f"1. training on {args.motions} motions, {args.batches} batches of {args.batch}")
        guess = train(renderer, args.motions, args.batches, args.batch)
        if args.save is not None:
            torch.save(guess.net.state_dict(), args.save)
    held_poses = motion_poses(scene, HELD_OUT_SEEDS, 10, 60)
    error = held_out_error(guess, renderer.render(held_poses), held_poses)
    spread = (np.abs(held_poses - space.default) / space.steps).mean(axis=0)
    print("   held out, mean absolute error in steps (the motions' own about the default pose): " + ", ".join(
        f"{name} {e:.2f} ({s:.2f})" for name, e, s in zip(space.names, error, spread, strict=True)))

    seeds = range(10, 10 + args.seeds)
    sequences = [silenv.make_sequence("random", renderer, frames=60, seed=s) for s in seeds]
    truths = [np.stack([q.truth(i) for i in range(q.n_frames)]) for q in sequences]
    print(f"\n2. greedy search, 60 renders per frame, the network's guess of the root and trunk as a soft anchor "
          f"(seeds {seeds[0]}-{seeds[-1]})")
    print("| weight | joint error (mm) | IoU |\n| --- | --- | --- |")
    dofs = [space.index(n) for n in GROUPS["root and trunk"]]
    for weight in (0.0, 1.0, 3.0):
        runs = [track_knowing(renderer, q, [], 60, s, anchor=guess.anchor(q, dofs), weight=weight)
                for q, s in zip(sequences, seeds, strict=True)]
        mm = np.mean([joint_errors_mm(scene, p, t).mean() for (p, _), t in zip(runs, truths, strict=True)])
        print(f"| {weight:g} | {mm:.1f} | {np.mean([np.mean(i) for _, i in runs]):.3f} |", flush=True)


if __name__ == "__main__":
    main()
