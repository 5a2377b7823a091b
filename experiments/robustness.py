"""The README's robustness figures: initialisation, loss recovery, frame differences and the motion prior.

    .venv/bin/python experiments/robustness.py [--out runs/robustness] [--seeds 10]

Every figure is measured on synthetic input with known ground truth (hand and body, 2 cameras at 80x60,
the hierarchical greedy search, 150 renders per frame unless said) and printed as Markdown tables, which
are also written to ``OUT/robustness.md``. About 1.5 minutes on 2 cores.

- Initialisation: random start offsets (up to 4 cm, 30 deg about each axis, the hand's abductions up to
  8 deg; the body's translations five times larger) and world scales 10-15 % off the model's; the share
  of starts whose fitted scale is within 3 %, the median errors and the median and mean IoU.
- Loss recovery: a scripted motion with two brusque jumps injected (40-70 deg about the vertical,
  10-30 deg of tilt, 2-4 cm, or five times that for the body, from one frame to the next); per jump,
  whether the 3D joint error came back under 20 mm (hand) or 50 mm (body) before the next jump or the
  end, and after how many frames; with and without ``recovery``.
- Frame differences: the renders per frame and the accuracy of every scripted motion with and without
  ``frame_differences``.
- Motion prior: a fast steady motion (the hand turning 8 deg and moving 4 mm per frame) at 50 renders per
  frame, with and without ``motion_prior``, and the scripted motions at three times their speed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from silenv.experiments.sweep_report import markdown_table
from silenv.input.sequences import SyntheticSequence
from silenv.model.scene import scripted_motions
from silenv.tracking.build import build, build_model, build_world, first_guess
from silenv.tracking.config import RunConfig
from silenv.tracking.initialise import initialise
from silenv.tracking.metrics import joint_errors_mm
from silenv.tracking.tracker import Tracker

SCALE_OFF = (0.85, 0.87, 0.9, 1.1, 1.13, 1.15)
BASE_MOTION = {"hand": "flexion", "body": "walk"}
BACK_MM = {"hand": 20.0, "body": 50.0}
JUMPS_AT = (20, 40)
FRAMES = 60


def _offsets(scene: str, rng: np.random.Generator) -> dict[str, float]:
    k = 1.0 if scene == "hand" else 5.0
    offsets = {f"root_t{a}": k * rng.uniform(-0.04, 0.04) for a in "xyz"}
    offsets.update({f"root_r{a}": rng.uniform(-30, 30) for a in "xyz"})
    if scene == "hand":
        offsets["*_abd"] = rng.uniform(-8, 8)
    return offsets


def initialisation_table(seeds: int, budget: int = 6000, guesses: dict[str, str] | None = None
                         ) -> list[dict[str, object]]:
    """The initialisation's figures per scene, with ``budget`` renders and, where ``guesses`` names one for the scene,
    a learned first guess (an ``init_guess`` setting, ``learned:FOLDER``)."""
    rows = []
    for scene in ("hand", "body"):
        guess = (guesses or {}).get(scene)
        scale_errors, translation, rotation, ious, renders, seconds = [], [], [], [], [], []
        for seed in tqdm(range(seeds), desc=f"initialisation {scene}"):
            rng = np.random.default_rng(seed)
            scale = float(rng.choice(SCALE_OFF))
            config = RunConfig(scene=scene, sequence="static", world_shape={"scale": scale})
            world, _ = build_world(config)
            model = build_model(config)
            space = world.scene.pose_space
            truth = space.clip(space.offset(_offsets(scene, rng)))
            fit = initialise(model, SyntheticSequence(world, truth[None]).target(0), seed=seed, renders=budget,
                             first_guess=first_guess(config.replace(init="auto", init_guess=guess), model))
            error = space.difference(fit.pose, truth)
            root = space.levels[0]
            scale_errors.append(abs(fit.shape["scale"] / scale - 1))
            translation.append(1000 * np.abs(error[root[~space.is_rotation[root]]]).max())
            rotation.append(np.degrees(np.abs(error[root[space.is_rotation[root]]]).max()))
            ious.append(fit.iou)
            renders.append(fit.renders)
            seconds.append(fit.seconds)
        rows.append({"scene": scene, "first guess": "learned" if guess else "grid", "starts": seeds,
                     "scale within 3 %": f"{np.mean(np.array(scale_errors) < 0.03):.0%}",
                     "median scale error": f"{100 * np.median(scale_errors):.1f} %",
                     "median root translation error (mm)": f"{np.median(translation):.1f}",
                     "median root rotation error (deg)": f"{np.median(rotation):.1f}",
                     "median IoU": f"{np.median(ious):.3f}", "mean IoU": f"{np.mean(ious):.3f}",
                     "renders": f"{np.mean(renders):.0f}",
                     "seconds": f"{np.mean(seconds):.1f}"})
    return rows


def _jumping(scene: str, seed: int) -> tuple[object, SyntheticSequence]:
    config = RunConfig(scene=scene, sequence=BASE_MOTION[scene], frames=FRAMES)
    world, base = build_world(config)
    space = world.scene.pose_space
    rng = np.random.default_rng(seed)
    k = 1.0 if scene == "hand" else 5.0
    trajectory = base.trajectory.copy()
    for frame in JUMPS_AT:
        jump = space.offset({"root_rz": rng.uniform(40, 70) * rng.choice([-1, 1]),
                             "root_rx": rng.uniform(10, 30) * rng.choice([-1, 1]),
                             "root_tx": k * rng.uniform(0.02, 0.04) * rng.choice([-1, 1]),
                             "root_tz": k * rng.uniform(-0.02, 0.02)}) - space.default
        trajectory[frame:] += jump
    return config, SyntheticSequence(world, space.clip(trajectory), name=f"{BASE_MOTION[scene]}+jumps")


def recovery_table(seeds: int, guesses: dict[str, str] | None = None) -> list[dict[str, object]]:
    """Loss recovery's figures per scene, off and on, and on with a learned guess (a ``recovery_guess`` setting,
    ``learned:FOLDER``) where ``guesses`` names one for the scene."""
    rows = []
    for scene in ("hand", "body"):
        guess = (guesses or {}).get(scene)
        for recovery, label in ((False, "off"), (True, "on"), *(((True, "on, learned guess"),) if guess else ())):
            back, frames_to, joint, renders, lost = [], [], [], [], []
            for seed in tqdm(range(seeds), desc=f"recovery {scene} {label}"):
                config, sequence = _jumping(scene, seed)
                run = build(config.replace(recovery=recovery, recovery_guess=guess if "learned" in label else None))
                result = run.tracker.run(sequence)
                errors = joint_errors_mm(result.scene, result.poses, result.truths, sequence.world_scene)
                ends = [*JUMPS_AT[1:], FRAMES]
                for start, end in zip(JUMPS_AT, ends, strict=True):
                    under = np.flatnonzero(errors[start:end] < BACK_MM[scene])
                    back.append(under.size > 0)
                    if under.size:
                        frames_to.append(int(under[0]))
                joint.append(errors.mean())
                renders.append(result.renders.mean())
                lost.append(result.summary()["lost_frames"])
            rows.append({"scene": scene, "recovery": label, "jumps": len(back),
                         f"back under {BACK_MM['hand']:.0f}/{BACK_MM['body']:.0f} mm": f"{np.mean(back):.0%}",
                         "median frames to get back": f"{np.median(frames_to):.0f}" if frames_to else "-",
                         "frames lost (IoU < 0.5)": f"{np.mean(lost):.1f}",
                         "mean joint error (mm)": f"{np.mean(joint):.1f}",
                         "mean renders per frame": f"{np.mean(renders):.0f}"})
    return rows


def frame_differences_table() -> list[dict[str, object]]:
    rows = []
    for scene, motions in scripted_motions().items():
        for motion in motions:
            figures = {}
            for on in (False, True):
                result = build(RunConfig(scene=scene, sequence=motion, frames=None, frame_differences=on)).track()
                figures[on] = result.summary()
            off, on_ = figures[False], figures[True]
            rows.append({"scene": scene, "motion": motion, "frames": off["frames"],
                         "DOF-frames held": f"{on_['frozen_share']:.0%}",
                         "renders per frame": f"{off['mean_renders_used']:.0f} -> {on_['mean_renders_used']:.0f}",
                         "budget saved": f"{1 - on_['mean_renders_used'] / off['mean_renders_used']:.0%}",
                         "joint error (mm)": f"{off['mean_joint_error_mm']:.1f} -> {on_['mean_joint_error_mm']:.1f}",
                         "IoU": f"{off['mean_iou']:.3f} -> {on_['mean_iou']:.3f}"})
    return rows


def motion_prior_table() -> list[dict[str, object]]:
    world, _ = build_world(RunConfig(sequence="static"))
    space = world.scene.pose_space
    t = np.linspace(0.0, 1.0, 16)[:, None]
    end = space.offset({"root_rz": 120, "root_tx": 0.06, "index_flex1": 60, "middle_flex1": 60})
    steady = SyntheticSequence(world, space.clip(space.default + t * (end - space.default)), name="steady turn")
    cases = [("hand", steady, 50, 1.0)] + [(scene, motion, 150, 3.0) for scene, motions in scripted_motions().items()
                                            for motion in motions]
    rows = []
    for scene, motion, budget, speed in cases:
        row: dict[str, object] = {"scene": scene, "motion": motion if isinstance(motion, str) else motion.name,
                                  "speed": f"x{speed:g}", "renders per frame": budget}
        for prior in (None, 0.8, 1.0):
            config = RunConfig(scene=scene, renders_per_frame=budget, motion_prior=prior,
                               sequence=motion if isinstance(motion, str) else "static", speed=speed, frames=None)
            run = build(config)
            if isinstance(motion, str):
                result = run.track()
            else:
                result = Tracker(run.model, renders_per_frame=budget, hooks=config.hooks(run.model)).run(motion)
            row[f"joint error (mm), prior {prior if prior is not None else 'off'}"] = \
                f"{result.summary()['mean_joint_error_mm']:.1f}"
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/robustness", help="folder for robustness.md")
    parser.add_argument("--seeds", type=int, default=10, help="random starts / jump sequences per scene")
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error(f"--seeds must be at least 1, got {args.seeds}")
    sections = [
        ("Initialisation from the first frame", initialisation_table(2 * args.seeds)),
        ("Loss recovery after injected jumps", recovery_table(args.seeds)),
        ("Frame differences", frame_differences_table()),
        ("Motion prior", motion_prior_table()),
    ]
    text = "\n".join(f"### {title}\n\n{markdown_table(pd.DataFrame(rows))}\n" for title, rows in sections)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "robustness.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
