"""Does scoring each limb by its own pixels buy accuracy per render? (a study for the partitioned search)

A research prototype on real motion (CMU 13_26 from 2 s, body, 3 cameras, 80x60, 10 Hz). For each frame t the
root, trunk and head are put at their true pose of frame t and the four limbs at their true pose of frame t-1:
the limb search has to bridge one frame of real motion. Two searches of the four limbs, round by round with
the same spreads (Gaussian, in DOF steps, halving from ``--spread``):

- ``sequential``: each round, the limbs one after the other, ``K`` candidates moving one limb each, scored by
  the whole image's XOR, the best kept if it lowers the error (4 K renders a round);
- ``simultaneous``: (``simultaneous/4``: its spread halving every 4 rounds, the sequential search's schedule per
  render) each round, ``K`` candidates moving all four limbs at once (independent draws), drawn with
  per-pixel part ids (``Renderer.render_parts``); each limb is scored by the XOR inside its own region (the
  pixels the limb covers in any candidate of the batch or in the current pose, grown by one pixel), its best
  configuration taken from the candidate that scores best there, the four combined into one pose that is
  rendered once more and kept if its whole-image XOR is lower (K + 1 renders a round). Inside a region that no
  other limb reaches, the region's XOR differs from the image's by a constant, so the per-limb choice is exact;
  where two limbs' regions overlap the scores interact, and the share of such pixels is reported.

Prints, per method and number of rounds: renders per frame, mean keypoint error of the limbs (mm) and
mean XOR over the frames. Run: ``python experiments/per_limb_scoring.py`` (about a minute, one core).
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

import numpy as np
from scipy import ndimage

import silenv

DATA = Path(os.environ.get("SILENV_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
# the README's Results settings on CMU 13_26 from 2 s
SETTINGS = {"scene": "body", "cameras": 3, "resolution": "80x60", "fps": 10, "frames": 30, "start_s": 2.0,
            "sequence": f"bvh:{DATA / 'mocap' / 'cmu_13_26_direct_traffic_wave.bvh'}"}


def limb_parts(scene, groups: list[list[str]]) -> list[np.ndarray]:
    """Part indices (into ``scene.part_names``) moved by each group: its DOFs' bodies and their descendants."""
    m, space = scene.model, scene.pose_space
    body_part = {m.body(name).id: i for i, name in enumerate(scene.part_names)}
    out = []
    for group in groups:
        roots = {int(m.jnt_bodyid[space.joint_of_dof[space.index(n)]]) for n in group}
        moved = set()
        for b in range(m.nbody):
            a = b
            while a > 0 and a not in roots:
                a = int(m.body_parentid[a])
            if a in roots:
                moved.add(b)
        out.append(np.array(sorted(body_part[b] for b in moved if b in body_part)))
    return out


def xor(images: np.ndarray, target: np.ndarray) -> np.ndarray:
    return (images != target[None]).reshape(len(images), -1).sum(axis=1)


def search(renderer, target, x, limbs, parts, method, rounds, k, spread, rng, halve_every=1):
    """Returns the final pose, renders used and the share of region pixels two limbs' regions shared."""
    space, steps = renderer.scene.pose_space, renderer.scene.pose_space.steps
    fx = int(xor(renderer.render(x[None]), target)[0])
    renders, overlap = 0, []
    for r in range(rounds):
        sd = spread * 0.5 ** (r // halve_every)
        if method == "sequential":
            for dofs in limbs:
                X = np.repeat(x[None], k, axis=0)
                X[:, dofs] += rng.normal(0.0, sd, (k, dofs.size)) * steps[dofs]
                X = space.clip(X)
                f = xor(renderer.render(X), target)
                renders += k
                i = int(f.argmin())
                if f[i] < fx:
                    x, fx = X[i], int(f[i])
        else:
            X = np.repeat(x[None], k, axis=0)
            for dofs in limbs:
                X[:, dofs] += rng.normal(0.0, sd, (k, dofs.size)) * steps[dofs]
            X = space.clip(np.concatenate([x[None], X]))  # row 0: the current pose (already known, not counted)
            ids = renderer.render_parts(X)  # (k+1, C, H, W) part index, -1 background
            renders += k
            wrong = (ids >= 0) != target[None]
            regions = []
            for p in parts:
                covered = np.isin(ids, p).any(axis=0)  # (C, H, W): the limb somewhere in this batch
                regions.append(ndimage.binary_dilation(covered, structure=np.ones((1, 3, 3), bool)))
            stack = np.stack(regions)
            shared = stack.sum(axis=0) > 1
            overlap.append(shared.sum() / max(1, stack.any(axis=0).sum()))
            combined = x.copy()
            for dofs, region in zip(limbs, regions, strict=True):
                score = (wrong & region[None]).reshape(len(X), -1).sum(axis=1)
                combined[dofs] = X[int(score.argmin()), dofs]
            fc = int(xor(renderer.render(combined[None]), target)[0])
            renders += 1
            whole = xor(np.stack([ids[i] >= 0 for i in range(len(X))]), target)
            i = int(whole.argmin())
            if fc <= whole[i] and fc < fx:
                x, fx = combined, fc
            elif whole[i] < fx:
                x, fx = X[i], int(whole[i])
    return x, fx, renders, (float(np.mean(overlap)) if overlap else 0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--spread", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    if a.k < 1 or not 0 < a.spread < math.inf or a.seed < 0:
        ap.error(f"--k must be at least 1, --spread a positive finite number and --seed at least 0, got {a.k}, "
                 f"{a.spread} and {a.seed}")
    run = silenv.build(silenv.RunConfig(**SETTINGS))
    renderer, sequence = run.model, run.sequence
    scene = renderer.scene
    space = scene.pose_space
    groups = [[space.names[i] for i in chain] for chain in space.chains]
    limb_names = [g for g in groups if any(n.endswith(("elbow", "knee")) for n in g)]
    limbs = [np.array([space.index(n) for n in g]) for g in limb_names]
    parts = limb_parts(scene, limb_names)
    keypoints = [i for i, n in enumerate(scene.keypoint_names)
                 if n.startswith(("left_", "right_")) and not n.endswith(("thigh", "upper_arm"))]
    print("limbs:", [g[0].rsplit("_", 1)[0] for g in limb_names], "parts:",
          [[scene.part_names[p] for p in ps] for ps in parts])
    print(f"{'method':15s} {'rounds':>6s} {'renders/frame':>13s} {'limb keypoint err (mm)':>22s} "
          f"{'XOR (px)':>8s} {'region overlap':>14s}")
    frames = range(1, sequence.n_frames)
    start_err = []
    for t in frames:
        x = sequence.truth(t).copy()
        for dofs in limbs:
            x[dofs] = sequence.truth(t - 1)[dofs]
        kp = np.linalg.norm(scene.keypoints(x)[keypoints] - scene.keypoints(sequence.truth(t))[keypoints], axis=-1)
        start_err.append(kp.mean() * 1000)
    print(f"{'start':15s} {0:6d} {0:13d} {np.mean(start_err):22.1f}")
    plans = [("sequential", 1, r) for r in (1, 2, 3, 4)] + [("simultaneous", 1, r) for r in (1, 2, 3)] + \
        [("simultaneous", len(limbs), r) for r in (4, 8, 12, 16)]
    for method, halve_every, rounds in plans:
        rng = np.random.default_rng(a.seed)
        errs, xs, used, ov = [], [], [], []
        for t in frames:
            target = sequence.target(t)
            truth = sequence.truth(t)
            x = truth.copy()
            for dofs in limbs:
                x[dofs] = sequence.truth(t - 1)[dofs]
            x, fx, renders, overlap = search(renderer, target, x, limbs, parts, method, rounds, a.k,
                                             a.spread, rng, halve_every)
            kp = np.linalg.norm(scene.keypoints(x)[keypoints] - scene.keypoints(truth)[keypoints], axis=-1)
            errs.append(kp.mean() * 1000)
            xs.append(fx)
            used.append(renders)
            ov.append(overlap)
        label = method if halve_every == 1 else f"{method}/{halve_every}"
        print(f"{label:15s} {rounds:6d} {np.mean(used):13.0f} {np.mean(errs):22.1f} {np.mean(xs):8.1f} "
              f"{(np.mean(ov) if method == 'simultaneous' else float('nan')):14.3f}", flush=True)


if __name__ == "__main__":
    main()
