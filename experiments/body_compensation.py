"""Where the greedy search's body error lies, and why correcting some DOFs of its estimate does not lower it.

A research study (README, "Learned proposals": what makes the body harder). On body ``random`` motions (3
cameras, 80x60, 60 frames, 60 renders per frame, seeds 10-19 by default):

1. The greedy search tracks with some DOFs known: put at their true value every frame and never searched, the
   other DOFs searched as the tracker searches them (the same optimiser through its ask/tell, renders counted
   and cached by the tracker's :class:`~silenv.tracking.objective.Objective`; the pose carried in, moved to the
   known values, is scored at no cost to the frame's budget, as the tracker scores the pose carried in).
   Knowing nothing reproduces the tracker's figures exactly. Rows "within S steps" put the known DOFs at the
   truth plus Gaussian noise of spread S steps, drawn afresh each frame (seeded): how exact a first guess of
   them must be to help.
2. The tracker's own estimates (``silenv.Tracker``) with one DOF, or a group, set to its true value. Where the
   search has made up for a wrong root with the trunk and hips, correcting them, even exactly, moves the body
   further from the truth and away from the silhouettes.
3. The tracker's drift: its joint error by ten-frame span, and the DOFs it gets most wrong.
4. First guesses as soft anchors instead: every DOF searched, the search ranking poses by their pixel error plus
   ``weight * sum(((x - guess) / spread) ** 2)`` over the anchored DOFs (a Gaussian prior of that spread, in
   pixels), so the silhouettes can overrule a guess. The guess of the root and trunk is the truth plus
   Gaussian noise of spread S steps (S the prior's spread too), drawn afresh each frame or drifting slowly
   (each frame's noise 0.9 of the last's plus fresh noise, as a network's error follows its images); the last
   rows anchor every DOF at the default pose with the spread of random motions (seeds 1,000,000 up; the
   motions' own statistics, which no real input shares).

Prints the mean joint (keypoint) error in mm and the mean IoU over the frames and seeds for each row. Run:
``.venv/bin/python experiments/body_compensation.py`` (about 2 minutes, one core).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np
import silenv.optimizers as optimizers
from silenv.optimizers.base import Problem

import silenv
from silenv.core.limits import MAX_RENDERS_PER_FRAME
from silenv.input.sequences import random_trajectory
from silenv.rendering.counts import iou
from silenv.tracking.metrics import joint_errors_mm
from silenv.tracking.objective import Objective

TRANSLATION, ROTATION = ["root_tx", "root_ty", "root_tz"], ["root_rx", "root_ry", "root_rz"]
TRUNK = ["trunk_flex", "trunk_lat", "trunk_rot"]
GROUPS = {"nothing": [], "root translation": TRANSLATION, "root rotation": ROTATION, "root": TRANSLATION + ROTATION,
          "root and trunk": TRANSLATION + ROTATION + TRUNK}
NOISY = [("root translation", 0.5), ("root and trunk", 0.25), ("root and trunk", 0.5), ("root and trunk", 1.0)]
SOFT = [(0.5, 0.0), (1.0, 0.0), (1.0, 0.9), (2.0, 0.0), (2.0, 0.9)]  # (spread S in steps, the noise's carry-over)
WEIGHTS = (1.0, 3.0)  # pixels per squared spread
Anchor = Callable[[int], tuple[np.ndarray, np.ndarray]]  # frame -> (guess, spread) per DOF; spread inf: none


def noisy_anchor(sequence: silenv.TargetSequence, space: silenv.PoseSpace, dofs: list[int], spread: float,
                 carry: float, seed: int) -> Anchor:
    """Guesses of ``dofs`` at the truth plus Gaussian noise of ``spread`` steps (each frame's noise ``carry`` of
    the last's plus fresh noise, scaled to keep the spread), the prior's spread ``spread`` steps; seeded."""
    rng = np.random.default_rng([seed, 2])
    z = rng.standard_normal(len(dofs))

    def anchor(frame: int) -> tuple[np.ndarray, np.ndarray]:
        nonlocal z
        if frame:
            z = carry * z + np.sqrt(1.0 - carry * carry) * rng.standard_normal(len(dofs))
        guess, sd = sequence.truth(frame).copy(), np.full(space.n_dof, np.inf)
        guess[dofs] += spread * space.steps[dofs] * z
        sd[dofs] = spread * space.steps[dofs]
        return guess, sd

    return anchor


def track_knowing(renderer: silenv.Renderer, sequence: silenv.TargetSequence, known: list[int],
                  renders: int, seed: int, noise: float = 0.0, anchor: Anchor | None = None,
                  weight: float = 0.0) -> tuple[np.ndarray, list[float]]:
    """Greedy tracking of ``sequence`` with the DOFs ``known`` set to the truth (plus Gaussian noise of spread
    ``noise`` steps, afresh each frame) each frame and not searched: the estimates ``(frames, n_dof)`` and
    each frame's IoU. With ``anchor`` the search ranks poses by their error plus ``weight`` times the sum of
    squared distances from the frame's guess in units of its spread (see the module docstring, part 4)."""
    space = renderer.scene.pose_space
    free = np.array([d for d in range(space.n_dof) if d not in known])
    levels = tuple(np.searchsorted(free, [d for d in level if d in free]) for level in space.levels
                   if any(d in free for d in level))
    names = tuple(space.names[d] for d in free)
    problem = Problem(space.lower[free], space.upper[free], space.steps[free], levels, names)
    search = optimizers.make("hierarchical-greedy")
    search.setup(problem, renders)
    rng, noise_rng = np.random.default_rng(seed), np.random.default_rng([seed, 1])
    objective = Objective(renderer, "xor", renders)  # counts and caches renders as the tracker's does
    pose, poses, ious = sequence.truth(0).copy(), [], []
    carried = None
    for frame in range(sequence.n_frames):
        truth = sequence.truth(frame).copy()
        truth[known] += noise * space.steps[known] * noise_rng.standard_normal(len(known))
        truth = space.clip(truth)
        objective.set_target(sequence.target(frame), carry=carried)
        moved = frame > 0 and not np.array_equal(pose[known], truth[known])
        pose[known] = truth[known]
        objective.grant(int(moved))  # the carried pose, moved to the known values: scored at no cost

        guess, sd = anchor(frame) if anchor is not None else (pose, np.full(space.n_dof, np.inf))

        def full(sub: np.ndarray) -> np.ndarray:
            out = np.repeat(pose[None], len(sub), axis=0)
            out[:, free] = sub
            return out

        def prior(x: np.ndarray, guess: np.ndarray = guess, sd: np.ndarray = sd) -> np.ndarray:
            return weight * (((x - guess) / sd) ** 2).sum(axis=1)

        search.start(pose[free], float(objective.evaluate(pose) + prior(pose[None])[0]), rng)
        while not objective.exhausted:
            asked = search.ask()
            if asked is None:
                break
            errors = objective.evaluate_affordable(full(asked))
            if errors.size == 0:
                break
            search.tell(asked[: errors.size], errors + prior(full(asked[: errors.size])))
        pose[free] = search.best_x
        carried = pose.copy()
        poses.append(carried)
        ious.append(objective.iou(pose))
    return np.array(poses), ious


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=10, help="random motions, seeds 10 up (default 10)")
    parser.add_argument("--renders", type=int, default=60, help="renders per frame (default 60)")
    args = parser.parse_args()
    renderer = silenv.make_renderer(silenv.load_scene("body", cameras=3), resolution=(80, 60), threads=1)
    scene, space = renderer.scene, renderer.scene.pose_space
    fewest = 2 * space.n_dof  # one step up and one down for each DOF
    if args.seeds < 1 or not fewest <= args.renders <= MAX_RENDERS_PER_FRAME:
        parser.error(f"--seeds must be at least 1 and --renders from {fewest} (the greedy search's fewest for the "
                     f"body) to {MAX_RENDERS_PER_FRAME:,}; got {args.seeds} and {args.renders}")
    seeds = range(10, 10 + args.seeds)
    sequences = [silenv.make_sequence("random", renderer, frames=60, seed=s) for s in seeds]
    truths = [np.stack([q.truth(i) for i in range(q.n_frames)]) for q in sequences]

    print(f"1. greedy search, {args.renders} renders per frame, with some DOFs known (seeds {seeds[0]}-{seeds[-1]})")
    print("| known (true every frame, not searched) | joint error (mm) | IoU |\n| --- | --- | --- |")
    rows = [(label, names, 0.0) for label, names in GROUPS.items()]
    rows += [(f"{label}, within {noise:g} steps", GROUPS[label], noise) for label, noise in NOISY]
    for label, names, noise in rows:
        known = [space.index(n) for n in names]
        runs = [track_knowing(renderer, q, known, args.renders, s, noise)
                for q, s in zip(sequences, seeds, strict=True)]
        mm = np.mean([joint_errors_mm(scene, p, t).mean() for (p, _), t in zip(runs, truths, strict=True)])
        print(f"| {label} | {mm:.1f} | {np.mean([np.mean(i) for _, i in runs]):.3f} |")

    estimates = [silenv.Tracker(renderer, "hierarchical-greedy", args.renders, seed=s).run(q).poses
                 for q, s in zip(sequences, seeds, strict=True)]
    est, tru = np.concatenate(estimates), np.concatenate(truths)
    targets = np.concatenate([[q.target(i) for i in range(q.n_frames)] for q in sequences])

    def figures(poses: np.ndarray) -> tuple[float, float]:
        """Mean joint error (mm) and IoU of ``poses`` against the truths and the targets."""
        return float(joint_errors_mm(scene, poses, tru).mean()), float(iou(renderer.render(poses), targets).mean())

    base, base_iou = figures(est)
    print(f"\n2. the tracker's estimates ({base:.1f} mm, IoU {base_iou:.3f}) with DOFs set to the truth")
    print("| set to the truth | joint error (mm) | change | IoU |\n| --- | --- | --- | --- |")
    for label, names in [*((n, [n]) for n in GROUPS["root and trunk"]), *list(GROUPS.items())[1:]]:
        moved = est.copy()
        idx = [space.index(n) for n in names]
        moved[:, idx] = tru[:, idx]
        mm, moved_iou = figures(moved)
        print(f"| {label} | {mm:.1f} | {mm - base:+.1f} | {moved_iou:.3f} |")

    by_frame = np.stack([joint_errors_mm(scene, p, t) for p, t in zip(estimates, truths, strict=True)]).mean(axis=0)
    spans = ", ".join(f"{by_frame[i:i + 10].mean():.1f}" for i in range(0, len(by_frame), 10))
    print(f"\n3. the tracker's drift: joint error (mm) by ten frames, {spans}")
    off = np.degrees(np.abs(est - tru)).mean(axis=0)
    rotations = [d for d in np.argsort(-off) if not space.names[d].startswith("root_t")][:6]
    print("   most wrong (mean deg): " + ", ".join(f"{space.names[d]} {off[d]:.1f}" for d in rotations))

    print("\n4. soft anchors: pixels plus weight * sum(((x - guess) / spread) ** 2), every DOF searched")
    print("| guess | weight | joint error (mm) | IoU |\n| --- | --- | --- | --- |")
    trunk = [space.index(n) for n in GROUPS["root and trunk"]]
    motions = np.concatenate([random_trajectory(scene, 60, seed=s) for s in range(1_000_000, 1_000_020)])
    spread = np.abs(motions - space.default).mean(axis=0) / np.sqrt(2 / np.pi)  # a Gaussian's from its mean |x|
    default = (space.default, np.where(spread > 0, spread, np.inf))
    anchors = [(f"root and trunk within {s:g} steps" + (f", noise carried {c:g}" if c else ""),
                lambda q, seed, s=s, c=c: noisy_anchor(q, space, trunk, s, c, seed)) for s, c in SOFT]
    anchors.append(("every DOF at the default pose, random motions' spread", lambda q, seed: lambda f: default))
    for label, make in anchors:
        for w in WEIGHTS:
            runs = [track_knowing(renderer, q, [], args.renders, s, anchor=make(q, s), weight=w)
                    for q, s in zip(sequences, seeds, strict=True)]
            mm = np.mean([joint_errors_mm(scene, p, t).mean() for (p, _), t in zip(runs, truths, strict=True)])
            print(f"| {label} | {w:g} | {mm:.1f} | {np.mean([np.mean(i) for _, i in runs]):.3f} |", flush=True)


if __name__ == "__main__":
    main()
