"""Tracking real input end to end: mask folders and a colour video, through ``silenv track``."""

import json

import cv2
import numpy as np
import pytest

from silenv.cli import main
from silenv.core.data import data_root
from silenv.core.exceptions import OptionError, SilenvWarning
from silenv.model.cameras import CameraRig
from silenv.tracking.build import build, build_world
from silenv.tracking.config import RunConfig


def _rendered_hand(cameras: int = 1, frames: int = 6):
    """The hand's abduction rendered at 160x120: masks as a segmentation of real video would give them."""
    world, sequence = build_world(RunConfig(sequence="abduction", cameras=cameras, resolution="160x120",
                                            frames=frames))
    return world, [sequence.target(f) for f in range(frames)]


def _summary(out):
    return json.loads((out / "summary.json").read_text())


def test_calibrated_mask_folders_of_two_cameras_track(tmp_path):
    world, targets = _rendered_hand(cameras=2)
    for c, camera in enumerate(world.rig):
        folder = tmp_path / "masks" / camera.name
        folder.mkdir(parents=True)
        for f, target in enumerate(targets):
            assert cv2.imwrite(str(folder / f"{f}.png"), target[c].astype(np.uint8) * 255)
        CameraRig([camera]).save(folder / "calibration.yaml")
    out = tmp_path / "run"
    # no --frames: real input is tracked to its end (6 frames; a synthetic motion's default is 60)
    assert main(["track", "--masks", str(tmp_path / "masks"), "--quiet", "--out", str(out)]) == 0
    summary = _summary(out)
    assert summary["cameras"] == world.rig.names and summary["frames"] == 6
    assert summary["config"]["frames"] is None
    assert summary["mean_iou"] > 0.95  # the default start (no truth) is the abduction's first pose
    assert "mean_dof_error_deg" not in summary  # no ground truth in real input
    assert summary["config"]["sequence"].startswith("masks:/")  # stored absolute, to repeat from anywhere
    assert (out / "video.mp4").stat().st_size > 0


def test_uncalibrated_masks_of_another_aspect_use_the_default_camera_and_init_auto(tmp_path):
    _, targets = _rendered_hand(cameras=1)
    folder = tmp_path / "person"
    folder.mkdir()
    for f, target in enumerate(targets):  # padded to 16:9 on both sides, as a wide video frame would be
        wide = np.zeros((120, 214), dtype=np.uint8)
        wide[:, 27:187] = target[0].astype(np.uint8) * 255
        assert cv2.imwrite(str(folder / f"frame{f}.jpg"), wide)
    out = tmp_path / "run"
    assert main(["track", "--masks", str(folder), "--cameras", "1", "--init", "auto", "--frames", "all", "--quiet",
                 "--no-video", "--out", str(out)]) == 0
    summary = _summary(out)
    assert summary["cameras"] == ["person"] and summary["init_iou"] > 0.9 and summary["mean_iou"] > 0.9


def test_a_colour_video_is_segmented_and_tracked(tmp_path):
    world, targets = _rendered_hand(cameras=1, frames=8)
    rng = np.random.default_rng(0)
    background = cv2.GaussianBlur(rng.integers(0, 120, (120, 160, 3), dtype=np.uint8), (7, 7), 0)
    path = tmp_path / "hand.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, (160, 120))  # its own rate
    for frame in [None] * 10 + targets:  # 10 frames of the empty scene first: the background to learn
        image = background.copy()
        if frame is not None:
            image[frame[0]] = (200, 190, 170)
        writer.write(image)
    writer.release()
    calibration = tmp_path / "camera.yaml"
    world.rig.save(calibration)
    out = tmp_path / "run"
    assert main(["track", "--video", str(path), "--start", "0.5", "--cameras", str(calibration), "--frames", "all",
                 "--segmentation", '{"method": "knn", "warmup": 10}', "--quiet", "--no-video",
                 "--out", str(out)]) == 0
    summary = _summary(out)
    assert summary["frames"] == 8 and summary["cameras"] == ["front"]  # 0.5 s at the video's 20 Hz: frame 10
    assert summary["mean_iou"] > 0.85


def test_real_input_settings_that_cannot_apply_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["track", "--masks", str(tmp_path), "--sequence", "flexion", "--out", str(tmp_path / "x")])
    assert "give one of --sequence, --bvh, --leap, --masks and --video" in capsys.readouterr().err
    with pytest.raises(OptionError, match="segmentation.*empty unless the sequence is a video"):
        RunConfig(sequence="flexion", segmentation={"method": "knn"})


def test_davis_person_masks_track_with_the_body_model():
    root = data_root()
    folder = None if root is None else root / "silhouettes" / "davis2016" / "lucia"
    if folder is None or not folder.is_dir():
        pytest.skip("the shared data (silhouettes/davis2016) is not on this machine")
    run = build(RunConfig(scene="body", cameras=1, sequence=f"masks:{folder}", frames=10, init="auto", fps=24))
    result = run.track()
    assert result.summary()["init_iou"] > 0.6 and result.ious.mean() > 0.6


def test_a_refused_first_frame_leaves_the_previous_run_alone(tmp_path, capsys):
    world, targets = _rendered_hand(cameras=1, frames=3)
    good, empty = tmp_path / "good", tmp_path / "empty"
    for folder, masks in ((good, targets), (empty, [np.zeros_like(targets[0])] + targets[1:])):
        folder.mkdir()
        for f, target in enumerate(masks):
            assert cv2.imwrite(str(folder / f"{f}.png"), target[0].astype(np.uint8))  # 0/1 masks, as numpy has them
    out = tmp_path / "run"
    assert main(["track", "--masks", str(good), "--cameras", "1", "--frames", "all", "--quiet", "--no-video",
                 "--out", str(out)]) == 0
    assert _summary(out)["mean_iou"] > 0.9  # 0/1 images read as binary
    with pytest.raises(SystemExit):
        main(["track", "--masks", str(empty), "--cameras", "1", "--frames", "all", "--init", "auto", "--quiet",
              "--out", str(out), "--overwrite"])
    assert "the first frame shows no object in camera(s) ['empty']: that camera's first mask is all background" \
        in capsys.readouterr().err
    assert (out / "summary.json").is_file()  # the previous run is still there


def test_real_input_tracked_without_placing_the_model_is_warned_about(tmp_path):
    _, targets = _rendered_hand(cameras=1, frames=2)
    folder = tmp_path / "shifted"
    folder.mkdir()
    for f, target in enumerate(targets):  # the hand moved far to one side: the default pose misses it
        assert cv2.imwrite(str(folder / f"{f}.png"), np.roll(target[0], 60, axis=1).astype(np.uint8) * 255)
    with pytest.warns(SilenvWarning, match="add init auto"):
        build(RunConfig(sequence=f"masks:{folder}", cameras=1, frames=2)).start_pose()


@pytest.mark.parametrize("setting, value", [("noise", "high"), ("speed", 3.0), ("world_shape", {"scale": 1.1})])
def test_synthetic_only_settings_are_refused_for_real_input(tmp_path, setting, value):
    with pytest.raises(OptionError, match=f"run setting '{setting}' shapes synthetic input"):
        build(RunConfig(sequence=f"masks:{tmp_path}", **{setting: value}))


def test_init_noise_with_init_auto_is_refused():
    with pytest.raises(OptionError, match="'init_noise' must be 0 with init 'auto'"):
        RunConfig(init="auto", init_noise=2.0)


def test_0_255_targets_are_not_mistaken_for_a_full_frame():
    import warnings

    from silenv.input.sequences import TargetSequence
    from silenv.tracking.build import start_pose

    run = build(RunConfig(sequence="abduction", frames=2))

    class Bytes(TargetSequence):  # a user's own sequence giving 0/255 masks, which the session accepts
        name, fps = "bytes", 25.0
        n_frames = 2

        def target(self, frame):
            return run.sequence.target(frame).astype(np.uint8) * 255

    with warnings.catch_warnings():
        warnings.simplefilter("error", SilenvWarning)
        start_pose(run.config, run.model, Bytes(), np.random.default_rng(0))


def test_real_input_named_without_frames_is_tracked_to_its_end_through_every_door(tmp_path):
    _, targets = _rendered_hand(cameras=1, frames=5)
    folder = tmp_path / "masks"
    folder.mkdir()
    for f, target in enumerate(targets):
        assert cv2.imwrite(str(folder / f"{f}.png"), target[0].astype(np.uint8) * 255)
    clip = f"masks:{folder}"
    assert RunConfig().replace(sequence=clip, cameras=1).frames is None
    assert RunConfig.from_dict({"sequence": clip}).frames is None
    assert RunConfig.from_dict({"sequence": clip, "frames": 3}).frames == 3  # frames given: kept
    assert RunConfig(sequence=clip, frames=4).replace(sequence=f"video:{tmp_path}/a.mp4").frames == 4  # real to real
    assert RunConfig(frames=10).replace(sequence=clip).frames == 10  # a config's own frames are kept
    assert RunConfig().replace(sequence="random").frames == 60  # synthetic motions keep the default
    run = build(sequence=clip, cameras=1)  # the library's door: the clip's 5 frames, not the default's 60
    assert run.sequence.n_frames == 5 and len(run.track().records) == 5
