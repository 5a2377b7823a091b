import cv2
import numpy as np
import pytest

from silenv.core.data import data_root
from silenv.core.exceptions import CalibrationError, InputError, OptionError, OutputError
from silenv.input.letterbox import Letterbox, letterbox_camera, letterbox_geometry, letterbox_mask
from silenv.input.masks import MaskFolderSequence, save_masks
from silenv.input.segmentation import segment_frames
from silenv.input.video import VideoSequence
from silenv.model.cameras import Camera, CameraRig

W, H = 80, 60


def disc(width, height, cx, cy, radius, value=255):
    """A grey image with a filled disc centred at (cx, cy), placed to 1/16 pixel."""
    image = np.zeros((height, width), dtype=np.uint8)
    cv2.circle(image, (round(cx * 16), round(cy * 16)), round(radius * 16), value, thickness=-1,
               lineType=cv2.LINE_8, shift=4)
    return image


def centroid(mask):
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


def write(folder, name, image):
    folder.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(folder / name), image)


def test_one_camera_folder_gives_bool_targets_named_after_the_folder(tmp_path):
    folder = tmp_path / "walk"
    for i in range(5):
        write(folder, f"{i:03d}.png", disc(160, 120, 40 + 10 * i, 60, 20))
    seq = MaskFolderSequence(folder, W, H)
    assert seq.n_frames == len(seq) == 5 and seq.image_shape == (1, H, W)
    assert seq.name == "masks:walk" and seq.camera_names == ["walk"] and seq.fps == 25.0
    assert seq.truth(0) is None and not seq.has_ground_truth and seq.world_scene is None and seq.rig is None
    assert seq.source_sizes == ((160, 120),) and seq.aspect == (pytest.approx(4 / 3),)
    target = seq.target(2)
    assert target.shape == (1, H, W) and target.dtype == bool and not target.flags.writeable
    np.testing.assert_allclose(centroid(target[0]), [(60 + 0.5) / 2 - 0.5, (60 + 0.5) / 2 - 0.5], atol=0.3)
    with pytest.raises(InputError, match="frames 0 to 4"):
        seq.target(5)


def test_frames_are_in_natural_order_and_cameras_too(tmp_path):
    for cam, size in (("cam10", (320, 240)), ("cam2", (160, 120))):
        for number, x in ((10, 0.7), (2, 0.5), (1, 0.3)):
            write(tmp_path / cam, f"frame_{number}.png", disc(*size, x * size[0], size[1] / 2, size[0] / 10))
    seq = MaskFolderSequence(tmp_path, W, H)
    assert seq.camera_names == ["cam2", "cam10"] and seq.image_shape == (2, H, W)
    assert seq.source_sizes == ((160, 120), (320, 240))
    assert [p.name for p in seq.files[0]] == ["frame_1.png", "frame_2.png", "frame_10.png"]
    xs = [[centroid(seq.target(i)[c])[0] for i in range(3)] for c in range(2)]
    np.testing.assert_allclose(xs, [[0.3 * W - 0.5, 0.5 * W - 0.5, 0.7 * W - 0.5]] * 2, atol=0.3)


def test_start_step_and_frames_pick_the_images(tmp_path):
    for i in range(10):
        write(tmp_path, f"{i}.png", disc(80, 60, 5 + 7 * i, 30, 4))
    seq = MaskFolderSequence(tmp_path, W, H, frames=2, start=2, step=3, fps=30)
    assert [p.name for p in seq.files[0]] == ["2.png", "5.png"] and seq.fps == 10.0
    assert centroid(seq.target(1)[0])[0] == pytest.approx(5 + 7 * 5, abs=0.1)
    assert MaskFolderSequence(tmp_path, W, H, start=7).n_frames == 3
    with pytest.raises(OptionError, match="at most 3 frames"):
        MaskFolderSequence(tmp_path, W, H, frames=4, start=7)
    with pytest.raises(OptionError, match="start=10 is past the last image"):
        MaskFolderSequence(tmp_path, W, H, start=10)
    with pytest.raises(OptionError, match="step must be a whole number of at least 1"):
        MaskFolderSequence(tmp_path, W, H, step=0)
    with pytest.raises(OptionError, match="fps must be a number"):
        MaskFolderSequence(tmp_path, W, H, fps=0)


def test_jpeg_and_grey_images_are_thresholded_at_mid_grey(tmp_path):
    truth = disc(160, 120, 70.3, 55.8, 30)
    image = truth.copy()
    image[:10] = 100  # dark grey is background
    image[-10:, :20] = 200  # light grey is object
    write(tmp_path, "0.jpg", image)
    cv2.imwrite(str(tmp_path / "1.jpeg"), image, [cv2.IMWRITE_JPEG_QUALITY, 40])
    read = cv2.imread(str(tmp_path / "1.jpeg"), cv2.IMREAD_GRAYSCALE)
    assert len(np.unique(read)) > 2  # JPEG did blur the edges
    expected = truth > 127
    expected[-10:, :20] = True
    for frame in range(2):
        mask = MaskFolderSequence(tmp_path, 160, 120).target(frame)[0]
        assert np.count_nonzero(mask ^ expected) < 0.02 * np.count_nonzero(expected)


@pytest.mark.parametrize("high", [1, 255, 65535], ids=["0/1", "0/255", "0/65535"])
def test_16_bit_masks_are_read_as_the_object_whatever_their_range(tmp_path, high):
    truth = disc(80, 60, 40.0, 30.0, 15) > 127
    cv2.imwrite(str(tmp_path / "0.png"), np.where(truth, high, 0).astype(np.uint16))
    assert cv2.imread(str(tmp_path / "0.png"), cv2.IMREAD_UNCHANGED).dtype == np.uint16
    np.testing.assert_array_equal(MaskFolderSequence(tmp_path, 80, 60).target(0)[0], truth)


def test_an_empty_mask_is_a_valid_frame(tmp_path):
    write(tmp_path, "0.png", np.zeros((120, 160), np.uint8))
    assert not MaskFolderSequence(tmp_path, W, H).target(0).any()


@pytest.mark.parametrize("src, width, height, expected", [
    ((854, 480), 80, 60, Letterbox(80 / 854, 0, 7, 80, 45)),
    ((480, 854), 80, 60, Letterbox(60 / 854, 23, 0, 34, 60)),
    ((160, 120), 80, 60, Letterbox(0.5, 0, 0, 80, 60)),
    ((40, 40), 80, 60, Letterbox(1.5, 10, 0, 60, 60)),
])
def test_letterbox_geometry_fits_and_centres(src, width, height, expected):
    box = letterbox_geometry(*src, width, height)
    assert box == pytest.approx(expected)


def test_wide_images_are_letterboxed_keeping_their_aspect(tmp_path):
    write(tmp_path / "full", "0.png", np.full((480, 854), 255, np.uint8))
    full = MaskFolderSequence(tmp_path / "full", W, H).target(0)[0]
    assert not full[:7].any() and full[7:52].all() and not full[52:].any()  # 45 rows of image, 7 + 8 of padding
    write(tmp_path / "dot", "0.png", disc(854, 480, 600, 100, 40))
    dot = MaskFolderSequence(tmp_path / "dot", W, H).target(0)[0]
    np.testing.assert_allclose(centroid(dot), [600.5 * 80 / 854 - 0.5, 100.5 * 45 / 480 - 0.5 + 7], atol=0.3)


@pytest.mark.parametrize("src", [(854, 480), (480, 854)])
@pytest.mark.parametrize("res", [(80, 60), (160, 120)])
def test_a_calibrated_point_lands_on_its_dot_in_the_letterboxed_image(tmp_path, src, res):
    width, height = src
    K = np.array([[0.9 * width, 0, width / 2 - 3.0], [0, 0.9 * width, height / 2 + 5.0], [0, 0, 1]])
    camera = Camera("original", K, np.eye(3), np.zeros(3), width, height, dist=[-0.1, 0.02, 0, 0, 0])
    points = np.array([[0.15, -0.1, 1.0], [-0.2, 0.12, 1.3]])
    for i, (u, v) in enumerate(camera.project(points)):
        write(tmp_path / "cam_a", f"{i}.png", disc(width, height, u, v, 0.06 * width))
    CameraRig([camera]).save(tmp_path / "cam_a" / "calibration.yaml")
    seq = MaskFolderSequence(tmp_path, *res)
    assert seq.rig is not None and seq.rig.names == ["cam_a"] and (seq.rig.width, seq.rig.height) == res
    projected = seq.rig[0].project(points)
    for i in range(2):
        assert np.linalg.norm(projected[i] - centroid(seq.target(i)[0])) < 1.0


def test_calibration_of_the_same_aspect_is_rescaled_and_of_another_refused(tmp_path):
    write(tmp_path, "0.png", disc(160, 120, 80, 60, 10))
    double = Camera.look_at("c", (0, -1, 0), (0, 0, 0), 320, 240, fovy_deg=40)
    CameraRig([double]).save(tmp_path / "calibration.json")
    rig = MaskFolderSequence(tmp_path, W, H).rig
    assert rig is not None and rig.names == [tmp_path.name]
    np.testing.assert_allclose(rig[0].K, letterbox_camera(double.at_resolution(160, 120), W, H).K)
    CameraRig([Camera.look_at("c", (0, -1, 0), (0, 0, 0), 300, 240, fovy_deg=40)]).save(tmp_path / "calibration.json")
    with pytest.raises(CalibrationError, match="calibrated for 300x240 images, but the images it belongs to are "
                                               "160x120"):
        MaskFolderSequence(tmp_path, W, H)


def _cameras(tmp_path, counts=(2, 2), size=(40, 30)):
    for c, count in enumerate(counts):
        for i in range(count):
            write(tmp_path / f"cam{c}", f"{i}.png", np.zeros(size[::-1], np.uint8))


def test_bad_folders_are_refused_with_what_to_do(tmp_path):
    with pytest.raises(InputError, match="mask folder .*nowhere does not exist; give a folder of PNG/JPEG masks"):
        MaskFolderSequence(tmp_path / "nowhere", W, H)
    (tmp_path / "file.png").write_bytes(b"")
    with pytest.raises(InputError, match="file.png is a file, not a folder"):
        MaskFolderSequence(tmp_path / "file.png", W, H)
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no masks")
    with pytest.raises(InputError, match="holds no images .* and no camera sub-folders"):
        MaskFolderSequence(tmp_path / "empty", W, H)


def test_bad_images_are_named(tmp_path):
    write(tmp_path, "0.png", np.zeros((30, 40), np.uint8))
    (tmp_path / "1.png").write_bytes(b"\x89PNG not really")
    with pytest.raises(InputError, match=r"image .*1\.png is empty or corrupt"):
        MaskFolderSequence(tmp_path, W, H)
    (tmp_path / "1.png").write_bytes(b"")
    with pytest.raises(InputError, match=r"image .*1\.png is empty or corrupt"):
        MaskFolderSequence(tmp_path, W, H)
    write(tmp_path, "1.png", np.zeros((31, 40), np.uint8))
    with pytest.raises(InputError, match=r"1\.png is 40x31, but 0\.png of the same camera is 40x30"):
        MaskFolderSequence(tmp_path, W, H)


def test_bad_camera_layouts_are_refused(tmp_path):
    _cameras(tmp_path / "counts", counts=(3, 2))
    with pytest.raises(InputError, match=r"different numbers of images \(cam0 3, cam1 2\)"):
        MaskFolderSequence(tmp_path / "counts", W, H)
    _cameras(tmp_path / "mixed")
    write(tmp_path / "mixed", "0.png", np.zeros((30, 40), np.uint8))
    with pytest.raises(InputError, match=r"holds images and also camera sub-folders with images \(cam0, cam1\)"):
        MaskFolderSequence(tmp_path / "mixed", W, H)
    _cameras(tmp_path / "hollow")
    (tmp_path / "hollow" / "cam2").mkdir()
    with pytest.raises(InputError, match="camera folder.* cam2 of .* hold no images"):
        MaskFolderSequence(tmp_path / "hollow", W, H)


def test_bad_calibrations_are_refused(tmp_path):
    camera = Camera.look_at("c", (0, -1, 0), (0, 0, 0), 40, 30, fovy_deg=40)
    _cameras(tmp_path / "partial")
    CameraRig([camera]).save(tmp_path / "partial" / "cam1" / "calibration.yml")
    with pytest.raises(InputError, match="camera folder.* cam0 of .* have no calibration file"):
        MaskFolderSequence(tmp_path / "partial", W, H)
    CameraRig([camera]).save(tmp_path / "partial" / "cam0" / "calibration.yml")
    assert MaskFolderSequence(tmp_path / "partial", W, H).rig.names == ["cam0", "cam1"]
    CameraRig([camera]).save(tmp_path / "partial" / "calibration.yml")
    with pytest.raises(InputError, match="calibration.yml is not read when .* has one sub-folder per camera"):
        MaskFolderSequence(tmp_path / "partial", W, H)
    _cameras(tmp_path / "two", counts=(1,))
    CameraRig([camera]).save(tmp_path / "two" / "cam0" / "calibration.yaml")
    CameraRig([camera]).save(tmp_path / "two" / "cam0" / "calibration.xml")
    with pytest.raises(InputError, match=r"several calibration files \(calibration.yaml, calibration.xml\)"):
        MaskFolderSequence(tmp_path / "two", W, H)
    (tmp_path / "two" / "cam0" / "calibration.xml").unlink()
    CameraRig([camera, Camera.look_at("d", (1, 0, 0), (0, 0, 0), 40, 30, fovy_deg=40)]).save(
        tmp_path / "two" / "cam0" / "calibration.yaml")
    with pytest.raises(CalibrationError, match=r"holds 2 cameras \(c, d\)"):
        MaskFolderSequence(tmp_path / "two", W, H)


# --- colour video -------------------------------------------------------------------------------------------
VIDEO_FRAMES, EMPTY_FRAMES, VIDEO_FPS = 40, 10, 20.0


def ellipse_truth(frame):
    """The moving ellipse's true mask (160x120); the first EMPTY_FRAMES show only the background."""
    mask = np.zeros((120, 160), np.uint8)
    if frame >= EMPTY_FRAMES:
        k = frame - EMPTY_FRAMES
        centre = (round(30 + k * 100 / (VIDEO_FRAMES - EMPTY_FRAMES - 1)), round(60 + 20 * np.sin(k / 5)))
        cv2.ellipse(mask, centre, (22, 14), 20, 0, 360, 255, thickness=-1)
    return mask > 0


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    """An MJPG AVI: a static textured background, a filled ellipse that moves, random specks in every frame."""
    rng = np.random.default_rng(0)
    path = tmp_path_factory.mktemp("video") / "ellipse.avi"
    background = cv2.GaussianBlur(cv2.resize(rng.integers(0, 256, (15, 20, 3), dtype=np.uint8), (160, 120),
                                             interpolation=cv2.INTER_NEAREST), (5, 5), 0)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), VIDEO_FPS, (160, 120))
    for i in range(VIDEO_FRAMES):
        frame = background.copy()
        frame[ellipse_truth(i)] = (40, 200, 230)
        for x, y in rng.integers(0, 118, (4, 2)):
            frame[y:y + 2, x:x + 2] = rng.integers(0, 256, 3)
        writer.write(frame)
    writer.release()
    return path


@pytest.mark.parametrize("method", ["mog2", "knn"])
def test_video_is_segmented_into_the_moving_ellipse(video, method):
    seq = VideoSequence(video, W, H, segmentation={"method": method})
    assert seq.n_frames == VIDEO_FRAMES and seq.image_shape == (1, H, W) and seq.fps == VIDEO_FPS
    assert seq.name == "video:ellipse" and seq.rig is None and seq.source_sizes == ((160, 120),)
    for i in range(VIDEO_FRAMES):
        mask = seq.target(i)[0]
        truth = letterbox_mask(ellipse_truth(i), W, H)
        if i < EMPTY_FRAMES:
            assert not mask.any()  # the specks of the background-only frames are gone
        else:
            assert np.count_nonzero(mask & truth) / np.count_nonzero(mask | truth) > 0.8
            assert cv2.connectedComponents(mask.astype(np.uint8))[0] == 2  # one blob besides the background


def test_segment_frames_keeps_the_largest_blob_above_min_area():
    background = np.full((60, 80, 3), 90, np.uint8)
    frames = [background] * 3 + [background.copy()]
    frames[3][10:30, 10:30] = 250  # 400 px
    frames[3][40:45, 60:65] = 250  # 25 px
    masks = list(segment_frames(frames, warmup=3, open_px=0, close_px=0))
    assert len(masks) == 4 and not any(m.any() for m in masks[:3])
    assert masks[3].sum() == 400 and masks[3][10:30, 10:30].all()
    assert not list(segment_frames(frames, warmup=3, min_area=401))[3].any()


def test_segment_frames_refuses_bad_options_and_frames():
    with pytest.raises(OptionError, match="method must be 'mog2' or 'knn'"):
        segment_frames([], method="grabcut")
    with pytest.raises(OptionError, match="warmup must be a whole number of at least 1"):
        segment_frames([], warmup=0)
    with pytest.raises(OptionError, match="learning_rate must be a number from 0 to 1"):
        segment_frames([], learning_rate=2.0)
    with pytest.raises(OptionError, match="learning_rate 0 breaks OpenCV's KNN"):
        segment_frames([], method="knn", learning_rate=0)
    with pytest.raises(InputError, match="must be a uint8 image"):
        list(segment_frames([np.zeros((60, 80, 3))]))
    with pytest.raises(InputError, match="changed size"):
        list(segment_frames([np.zeros((60, 80, 3), np.uint8), np.zeros((61, 80, 3), np.uint8)], warmup=1))


def test_video_start_step_frames_and_fps(video):
    seq = VideoSequence(video, W, H, start=4, step=2, frames=5, segmentation={"min_area": 0})
    assert seq.n_frames == 5 and seq.fps == VIDEO_FPS / 2
    assert VideoSequence(video, W, H, fps=50, start=30).fps == 50 and len(VideoSequence(video, W, H, start=30)) == 10
    with pytest.raises(OptionError, match="frames=11 from start=30 .* it has 40 frames, so at most 10 fit"):
        VideoSequence(video, W, H, start=30, frames=11)
    with pytest.raises(InputError, match="yields no frames from start=40: it has 40"):
        VideoSequence(video, W, H, start=40)


def test_bad_video_sources_are_refused(tmp_path, video):
    for index in (0, "0"):
        with pytest.raises(OptionError, match="camera 0 is live and never ends: give frames="):
            VideoSequence(index, W, H)
    with pytest.raises(InputError, match="OpenCV cannot open camera 99: no such camera"):
        VideoSequence(99, W, H, frames=3)
    with pytest.raises(InputError, match="video file .*missing.avi does not exist"):
        VideoSequence(tmp_path / "missing.avi", W, H)
    (tmp_path / "text.avi").write_text("not a video")
    with pytest.raises(InputError, match="OpenCV cannot open video .*text.avi"):
        VideoSequence(tmp_path / "text.avi", W, H)
    with pytest.raises(InputError, match="is not a file"):
        VideoSequence(tmp_path, W, H)
    with pytest.raises(OptionError, match=r"unknown segmentation option\(s\) \['kernel'\]"):
        VideoSequence(video, W, H, segmentation={"kernel": 3})


def test_a_segmented_video_saved_as_masks_reads_back_the_same(tmp_path, video):
    calibration = tmp_path / "camera.yaml"
    CameraRig([Camera.look_at("c", (0, -1, 0), (0, 0, 0), 160, 120, fovy_deg=40)]).save(calibration)
    seq = VideoSequence(video, 120, 60, frames=15, calibration=calibration)
    assert seq.rig is not None and seq.rig.names == ["ellipse"] and seq.rig[0].cx == pytest.approx(80 * 0.5 - 0.5 + 20)
    save_masks(seq, tmp_path / "masks")
    back = MaskFolderSequence(tmp_path / "masks", 120, 60)
    assert back.n_frames == 15
    np.testing.assert_array_equal(np.stack([back.target(i) for i in range(15)]),
                                  np.stack([seq.target(i) for i in range(15)]))
    assert back.rig is not None
    np.testing.assert_allclose(back.rig[0].K, seq.rig[0].K, atol=1e-9)
    with pytest.raises(OutputError, match="already holds images"):
        save_masks(seq, tmp_path / "masks")


def test_a_real_davis_sequence_loads_letterboxed():
    root = data_root()
    folder = None if root is None else root / "silhouettes" / "davis2016" / "lucia"
    if folder is None or not folder.is_dir():
        pytest.skip("no shared data folder with silhouettes/davis2016/lucia (set SILENV_DATA)")
    seq = MaskFolderSequence(folder, W, H)
    assert seq.n_frames == 70 and seq.name == "masks:lucia" and seq.source_sizes == ((854, 480),)
    targets = np.stack([seq.target(i) for i in range(70)])
    assert targets.shape == (70, 1, H, W)
    assert targets[:, :, 7:52].sum(axis=(1, 2, 3)).min() > 20  # the woman is in every frame
    assert not targets[:, :, :7].any() and not targets[:, :, 52:].any()  # padding rows stay background
