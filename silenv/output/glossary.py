"""What every column of ``metrics.csv``, every key of ``summary.json`` and every run setting means.

The one place these are described: ``report.html``'s glossary, ``silenv outputs`` (and so the README's
tables) and ``silenv track``'s flags and their help are made from the tables below, and the suite checks
that every column and key a run writes is found here. Per-DOF
columns are patterns: ``<dof>`` stands for a DOF name (``index_flex1``), ``<camera>`` for a camera name,
``<n>`` for a threshold; a DOF's unit is ``deg`` for rotations and ``mm`` for translations.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["Entry", "METRICS_COLUMNS", "SUMMARY_KEYS", "CONFIG_FIELDS", "describe", "undocumented", "markdown"]


@dataclass(frozen=True)
class Entry:
    """One documented column or key: its name (``<dof>`` in a pattern), unit, meaning and presence; for a run
    setting, the command line's flag when it is not the name with dashes."""

    name: str
    unit: str
    meaning: str
    when: str = "always"
    flag: str | None = None

    def matches(self, name: str) -> bool:
        if "<" not in self.name:
            return name == self.name
        pattern = re.sub(r"<[a-z]+>", ".+", re.escape(self.name).replace(r"\<", "<").replace(r"\>", ">"))
        return re.fullmatch(pattern, name) is not None


_GT = "synthetic input (ground truth known)"
_INIT = "init auto or auto-pose"

METRICS_COLUMNS: tuple[Entry, ...] = (
    Entry("frame", "index", "the frame's index in the sequence, from 0"),
    Entry("error", "measure", "the error the optimiser minimised at the frame's final pose, in the run's error "
                              "measure (summary.json `error`; the default `xor` is `pixel_error`)"),
    Entry("pixel_error", "pixels", "pixels where the input and model silhouettes differ (XOR), summed over cameras"),
    Entry("iou", "0-1", "intersection over union of the input and model silhouettes, over all cameras"),
    Entry("iou_<camera>", "0-1", "the same IoU in one camera (named as in summary.json `cameras`)"),
    Entry("renders", "renders", "new poses rendered in this frame: what the budget counts (at most "
                                "`renders_per_frame`, plus the extra renders of a loss recovery frame)"),
    Entry("evaluations", "poses", "poses the optimiser asked about in this frame, counting revisits, which are "
                                  "served from a cache and cost no render"),
    Entry("seconds", "s", "wall-clock time spent on this frame"),
    Entry("skipped", "0/1", "1 when a wall-clock run (`realtime_hz`) had no time for this frame: the previous "
                            "pose was carried over unchanged"),
    Entry("empty_cameras", "cameras", "cameras whose input silhouette is empty in this frame (the object is out "
                                      "of their view)"),
    Entry("joint_error_mm", "mm", "mean 3D distance between true and tracked keypoints (joint centres, "
                                  "fingertips)", _GT),
    Entry("err_deg_<dof>", "deg", "absolute error of a rotational DOF, wrapped to [0, 180]", _GT),
    Entry("err_mm_<dof>", "mm", "absolute error of a translational DOF", _GT),
    Entry("pose_deg_<dof>", "deg", "tracked value of a rotational DOF"),
    Entry("pose_mm_<dof>", "mm", "tracked value of a translational DOF"),
    Entry("true_deg_<dof>", "deg", "true value of a rotational DOF", _GT),
    Entry("true_mm_<dof>", "mm", "true value of a translational DOF", _GT),
)

CONFIG_FIELDS: tuple[Entry, ...] = (
    Entry("scene", "name/path", "a built-in scene name, a scene description .json or an MJCF .xml"),
    Entry("cameras", "", "1, 2 or 3 cameras of the scene's rig, a list of camera names, 'mjcf' (the MJCF's own "
                         "cameras) or a calibration file"),
    Entry("resolution", "WxH", "camera image size, WIDTHxHEIGHT"),
    Entry("backend", "", "renderer backend: auto (fast where it draws the scene, else raycast), fast, raycast or "
                         "mujoco"),
    Entry("backend_options", "", "options of the renderer backend, e.g. {\"parallel_units\": 32}"),
    Entry("threads", "threads", "threads the renderer shares a large batch out to (fast and raycast backends; null: "
                                "every core this process may use, or SILENV_THREADS; sweeps and training share the "
                                "cores out between their workers)"),
    Entry("sequence", "", "a scripted motion of the scene, 'random', 'static', a recording of real motion: "
                          "bvh:FILE (body motion capture) or leap:FILE (a Leap Motion hand recording), or real "
                          "input: masks:DIR (binary mask images) or video:FILE (a colour video, segmented)"),
    Entry("frames", "frames", "frames to track (null, or `--frames all`: the motion's own length, a recording "
                              "to its end); real input named without frames is tracked to its end"),
    Entry("fps", "Hz", "frame rate of the sequence: a motion is sampled at it, real input is taken to be filmed "
                       "at it (null: 25 Hz; a video's own rate)"),
    Entry("speed", "factor", "motion speed factor"),
    Entry("start_s", "s", "where in the motion (the recording, the real input) the sequence begins, in seconds",
          flag="--start"),
    Entry("noise", "", "segmentation noise of the input: none, low, medium, high, or an object such as "
                       "{\"boundary\": 1, \"salt_pepper\": 0.01}"),
    Entry("world_shape", "", "shape parameters (scale, segment names) of the world that makes the targets"),
    Entry("model_shape", "", "shape parameters of the model being fitted"),
    Entry("optimizer", "", "optimiser name (see `silenv.optimizers.available()`), nevergrad:NAME for any nevergrad "
                           "optimiser, sb3:FOLDER for a policy trained by `silenv train`, or "
                           "learned:FOLDER[@SEARCH] for a network trained by `silenv train --algo proposal` or "
                           "`--algo pose` (learned:hand: the one shipped for the hand, 2 cameras at 80x60; "
                           "learned:body: the pose network shipped for the body, 3 cameras at 80x60)"),
    Entry("preset", "", "optimiser preset, e.g. paper or fast for hierarchical-greedy (null: the optimiser's "
                        "defaults)"),
    Entry("optimizer_options", "", "optimiser options, e.g. {\"refine\": true}", flag="--options"),
    Entry("renders_per_frame", "renders", "the budget: renders per frame (150 in the paper)", flag="--budget"),
    Entry("motion_prior", "0-1", "predict each frame's start pose from the last two estimates, with this damping "
                                 "(null: off)"),
    Entry("recovery", "bool", "detect a lost track (IoU falling below 0.8 of its recent level, in all cameras or "
                              "one, or suddenly below 0.9 of it) and restart it from hypotheses, with "
                              "`renders_per_frame` extra renders in each of up to 3 recovery frames "
                              "(silenv.tracking.recovery)"),
    Entry("recovery_guess", "", "a learned guess that refines loss recovery's hypotheses by rounds of error feedback: "
                                "learned:FOLDER, a proposal network (silenv train "
                                "--algo proposal; a pose network, --algo pose, sets its anchored DOFs to its guess "
                                "instead), or learned:hand-recovery / learned:body-recovery, shipped for 2 "
                                "cameras at 80x60 (null: the hypotheses alone; needs recovery)"),
    Entry("frame_differences", "bool", "hold still the DOFs whose parts lie only where the input did not change "
                                       "since the previous frame, so no budget goes on them "
                                       "(silenv.tracking.frame_differences)"),
    Entry("realtime_hz", "Hz", "advance frames on the wall clock at this rate instead of on the render budget "
                               "(null: off)"),
    Entry("error", "", "the error measure the optimiser minimises: xor, normalized, iou or chamfer"),
    Entry("init", "", "the start pose: truth (the true first pose; the default pose without ground truth), "
                      "default (the scene's default pose), auto (fit pose and shape to the first frame, "
                      "silenv.tracking.initialise) or auto-pose (fit the pose only)"),
    Entry("init_renders", "renders", "renders the automatic initialisation may spend (before the first frame, "
                                     "outside every frame's budget)"),
    Entry("init_guess", "", "a learned first guess for init auto/auto-pose: the grid is coarser (60-degree "
                            "steps), the network moves its best orientations, of which the best four are then "
                            "searched over the root: learned:FOLDER, a proposal network trained on the root's "
                            "corrections (silenv train --algo proposal; a pose network, --algo pose, sets its "
                            "anchored DOFs to its guess instead; null: the grid alone, each of its best searched)"),
    Entry("init_noise", "steps", "start pose offset (init truth or default), standard deviation in steps per "
                                 "DOF"),
    Entry("segmentation", "", "options of the video segmentation (video:FILE), e.g. {\"method\": \"knn\", "
                              "\"warmup\": 10}: method (mog2 or knn), history, threshold, open_px, close_px, "
                              "min_area, warmup, learning_rate (silenv.input.segmentation.segment_frames)"),
    Entry("seed", "", "seed of the noise, the start offset and stochastic optimisers"),
)

SUMMARY_KEYS: tuple[Entry, ...] = (
    Entry("silenv_version", "", "the silenv version that wrote the run"),
    Entry("interrupted", "bool", "true when Ctrl-C or SIGTERM stopped the run before its last frame"),
    Entry("frames", "frames", "frames recorded (fewer than `frames_in_sequence` when interrupted)"),
    Entry("frames_in_sequence", "frames", "frames the sequence holds"),
    Entry("mean_iou", "0-1", "mean of `iou` over the frames", "at least one frame"),
    Entry("min_iou", "0-1", "lowest `iou` of a frame", "at least one frame"),
    Entry("loss_iou", "0-1", "a frame whose IoU is below this is counted lost", "at least one frame"),
    Entry("lost_frames", "frames", "frames whose IoU is below `loss_iou`", "at least one frame"),
    Entry("tracking_loss_rate", "0-1", "`lost_frames` / `frames`", "at least one frame"),
    Entry("losses", "losses", "runs of consecutive lost frames (metrics: silenv.tracking.metrics)",
          "at least one frame"),
    Entry("recovered_losses", "losses", "losses followed by a frame at or above `loss_iou` before the sequence ends",
          "at least one frame"),
    Entry("mean_frames_to_reacquire", "frames", "mean length of the recovered losses (null: none recovered)",
          "at least one frame"),
    Entry("mean_iou_<camera>", "0-1", "mean IoU of one camera over the frames", "at least one frame"),
    Entry("mean_pixel_error", "pixels", "mean of `pixel_error` (XOR count) over the frames", "at least one frame"),
    Entry("mean_dof_error_deg", "deg", "mean absolute error over all rotational DOFs and frames", _GT),
    Entry("median_dof_error_deg", "deg", "median of the same errors (0 when most DOFs are exact)", _GT),
    Entry("max_dof_error_deg", "deg", "largest error of a rotational DOF in any frame", _GT),
    Entry("moving_dofs", "", "the DOFs whose true value moves in the sequence (spans more than 0.5 deg or 1 mm)",
          _GT),
    Entry("mean_moving_dof_error_deg", "deg", "mean absolute error over the rotational DOFs that move (null: none "
                                              "moves)", _GT),
    Entry("frames_under_<n>deg", "0-1", "share of frames whose mean error over the moving rotational DOFs is "
                                        "under n = 5 and 10 deg", _GT),
    Entry("frames_under_<n>mm", "0-1", "share of frames whose `joint_error_mm` is under n = 20 and 50 mm", _GT),
    Entry("mean_translation_error_mm", "mm", "mean absolute error of the translational DOFs", _GT),
    Entry("mean_joint_error_mm", "mm", "mean of `joint_error_mm` over the frames", _GT),
    Entry("max_joint_error_mm", "mm", "largest `joint_error_mm` of a frame", _GT),
    Entry("truth_clipped", "", "DOFs whose recorded motion left the model's bounds, with the share of frames "
                               "clipped to them", "recordings (bvh:, leap:) that leave the bounds"),
    Entry("frames_with_empty_target", "frames", "frames where at least one camera's input is empty",
          "at least one frame"),
    Entry("skipped_frames", "frames", "frames a wall-clock run had no time for (`skipped` = 1)", "at least one frame"),
    Entry("renders_per_frame", "renders", "the budget per frame", "at least one frame"),
    Entry("mean_renders_used", "renders", "mean of `renders` over the frames (below the budget when the search "
                                          "converged early)", "at least one frame"),
    Entry("frames_per_second", "Hz", "frames tracked per second of wall-clock time, report writing excluded",
          "at least one frame"),
    Entry("wall_seconds", "s", "wall-clock time of the tracking", "at least one frame"),
    Entry("scene", "", "the model's scene name"),
    Entry("sequence", "", "the sequence's name"),
    Entry("optimizer", "", "the optimiser's registered name"),
    Entry("optimizer_options", "", "every option of the optimiser as it ran, defaults included"),
    Entry("preset", "", "the preset whose options the optimiser ran with, by name, also when it was not asked for "
                        "but the options equal it (hierarchical-greedy's defaults are `paper`); null when they "
                        "match none"),
    Entry("realtime_hz", "Hz", "the wall-clock rate, or null when frames advance on the budget"),
    Entry("backend", "", "the renderer backend that ran (`auto` resolved)"),
    Entry("threads", "threads", "threads the renderer could share a batch out to (batches under 16 images run on one; "
                                "null for the mujoco backend)"),
    Entry("resolution", "[W, H]", "camera image width and height in pixels"),
    Entry("cameras", "", "the cameras' names, in order"),
    Entry("error", "", "the error measure the optimiser minimised (metrics.csv `error`)"),
    Entry("seed", "", "the seed of the run"),
    Entry("hooks", "", "between-frame hooks that ran (e.g. ConstantVelocity for the motion prior)"),
    Entry("init_renders", "renders", "renders the automatic initialisation spent", _INIT),
    Entry("init_seconds", "s", "wall-clock time of the initialisation", _INIT),
    Entry("init_iou", "0-1", "IoU of the initialised pose and shape on the first frame", _INIT),
    Entry("init_pixel_error", "pixels", "XOR count of the initialised pose and shape on the first frame",
          _INIT),
    Entry("init_shape", "", "the shape parameters the model tracked with (fitted by init auto)",
          _INIT),
    Entry("recovery_attempts", "losses", "losses the loss recovery acted on", "recovery on"),
    Entry("recovery_successes", "losses", "of those, losses found again: a good frame came within their recovery "
                                          "frames, or the last of them was back above 0.8 of the reference "
                                          "(held at a new level; the others were given up, or the run ended "
                                          "first)",
          "recovery on"),
    Entry("frozen_share", "0-1", "share of DOF-frames the frame differences held still", "frame_differences on"),
    Entry("config", "", "the run's settings as given (RunConfig): `silenv track --config summary.json` repeats "
                        "the run; its keys are the settings below", "runs made from a RunConfig"),
    *(Entry(f"config.{e.name}", e.unit, e.meaning, "runs made from a RunConfig") for e in CONFIG_FIELDS),
)

_FILES = {"metrics.csv": METRICS_COLUMNS, "summary.json": SUMMARY_KEYS}


def describe(file: str, name: str) -> Entry | None:
    """The entry documenting column or key ``name`` of ``file`` (``metrics.csv`` or ``summary.json``)."""
    return next((e for e in _FILES[file] if e.matches(name)), None)


def undocumented(file: str, names: list[str]) -> list[str]:
    """Those of ``names`` (columns, or keys with nested ones as ``config.scene``) that no entry documents."""
    return [n for n in names if describe(file, n) is None]


def _table(entries: tuple[Entry, ...], what: str) -> list[str]:
    lines = [f"| {what} | unit | meaning | present |", "| --- | --- | --- | --- |"]
    lines += [f"| `{e.name}` | {e.unit} | {e.meaning} | {e.when} |" for e in entries]
    return lines


def markdown() -> str:
    """The README's tables of ``metrics.csv`` columns and ``summary.json`` keys (``silenv outputs``)."""
    return "\n".join([
        "#### `metrics.csv`: one row per frame", "", *_table(METRICS_COLUMNS, "column"), "",
        "#### `summary.json`", "", *_table(SUMMARY_KEYS, "key"), "",
    ])
