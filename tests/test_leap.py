"""Leap Motion recordings -> hand DOFs (silenv.input.leap): known synthetic frames, bad files, the real recordings.

The real recordings live outside the repository (``<workspace>/shared/data/hand``, or ``$SILENV_DATA/hand``);
their tests skip when the files are absent.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import silenv
from silenv.core.data import data_root
from silenv.core.exceptions import InputError, OptionError, SceneError
from silenv.input.leap import FINGERS, leap_trajectory, read_leap

DATA = (data_root() or Path(__file__).resolve().parents[2] / "shared" / "data") / "hand"
REAL = ("leap_grab.json", "leap_HandSplay-110fps.json", "leap_pinch.json", "leap_gun.json")
BONE_MM = (40.0, 25.0, 18.0)  # proximal, middle, distal in the synthetic hand
T0_US = 12_439_534_551  # a timestamp as large as the real files'


@pytest.fixture(scope="module")
def hand():
    return silenv.load_scene("hand", cameras=1)


def _real(name: str) -> Path:
    path = DATA / name
    if not path.is_file():
        pytest.skip(f"Leap recording {path} is absent (set SILENV_DATA to the folder holding hand/)")
    return path


def _converted(scene, path, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the clipping warning: what it reports is checked here
        return leap_trajectory(scene, path, **kwargs)


def _deg(scene, trajectory, name: str) -> np.ndarray:
    return np.degrees(trajectory.poses[:, scene.pose_space.index(name)])


# --- synthetic recordings ------------------------------------------------------------------------------------
def _chain(start: np.ndarray, directions: list[np.ndarray]) -> np.ndarray:
    """mcp, pip, dip, tip from the mcp and the three bones' directions (palm frame, mm)."""
    points = [start]
    for length, d in zip(BONE_MM, directions, strict=True):
        points.append(points[-1] + length * np.asarray(d) / np.linalg.norm(d))
    return np.array(points)


def _bent(angles_deg: tuple[float, float, float]) -> list[np.ndarray]:
    """Bone directions in the palm frame after flexions (degrees, cumulative) about x, from the fingers' z."""
    total, out = 0.0, []
    for a in angles_deg:
        total += np.radians(a)
        out.append(np.array([0.0, -np.sin(total), np.cos(total)]))
    return out


def _hand_points(scene, posed: bool) -> np.ndarray:
    """(5, 4, 3) mm in the palm frame (x thumb side, y back of the hand, z fingers): a flat hand, or the posed
    one of the known-angle test: index 90 deg at the MCP, middle 45 deg at the PIP, little abducted 15 deg."""
    names = scene.keypoint_names
    rest = scene.keypoints(scene.pose_space.default) * 1e3  # the default pose's palm frame is the world's
    chains = []
    for f in FINGERS:
        mcp = rest[names.index(f"{f}1")]
        zero = rest[names.index(f"{f}2")] - mcp  # the model's zero-pose direction (the thumb's is oblique)
        bones = [zero] * 3
        if posed and f == "index":
            bones = _bent((90, 0, 0))
        elif posed and f == "middle":
            bones = _bent((0, 45, 30))  # the distal phalanx as the model couples it (2/3 of 45)
        elif posed and f == "little":
            bones = [Rotation.from_euler("y", -15, degrees=True).apply(b) for b in bones]
        chains.append(_chain(mcp, bones))
    return np.array(chains)


def _frame(t_s: float, points: np.ndarray, palm: Rotation, centre_mm: np.ndarray, hand_type: str = "right") -> dict:
    """A Leap frame of the hand ``points`` (palm frame, mm) with its palm frame at ``palm`` (device frame)."""
    matrix = palm.as_matrix()
    hand_id = 7
    pointables = [{"handId": hand_id, "type": k, "id": 70 + k, "tool": False,
                   **{key: list(centre_mm + matrix @ p) for key, p in
                      zip(("mcpPosition", "pipPosition", "dipPosition", "tipPosition"), points[k], strict=True)}}
                  for k in range(5)]
    return {"timestamp": T0_US + round(t_s * 1e6), "id": round(t_s * 1e3),
            "hands": [{"id": hand_id, "type": hand_type, "palmPosition": list(centre_mm),
                       "palmNormal": list(-matrix[:, 1]), "direction": list(matrix[:, 2])}],
            "pointables": pointables}


# Palm down over the device, fingers away from the user (-z), thumb to the left (-x): a right hand.
PALM_DOWN = Rotation.from_matrix(np.array([[-1.0, 0, 0], [0, 1, 0], [0, 0, -1]]))
CENTRE = np.array([10.0, 200.0, 5.0])
MOVE = np.array([10.0, 20.0, 30.0])  # mm in the device frame
TURN = Rotation.from_euler("xyz", [25, -40, 60], degrees=True)  # an arbitrary turn of the whole hand


def _write(tmp_path: Path, frames: list[dict], name: str = "clip.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps({"metadata": {"formatVersion": 0.1, "frames": len(frames)}, "frames": frames}))
    return path


@pytest.fixture
def synthetic(tmp_path, hand):
    flat, posed = _hand_points(hand, False), _hand_points(hand, True)
    frames = [
        _frame(0.0, flat, PALM_DOWN, CENTRE),
        _frame(0.1, posed, PALM_DOWN, CENTRE),
        {"timestamp": T0_US + 150_000, "hands": [], "pointables": []},  # the hand lost for a frame
        _frame(0.2, posed, Rotation.from_euler("y", 30, degrees=True) * PALM_DOWN, CENTRE + MOVE),
        _frame(0.3, posed, TURN * PALM_DOWN, CENTRE),
    ]
    return _write(tmp_path, frames)


def test_read_leap_keeps_the_frames_with_a_right_hand(synthetic):
    rec = read_leap(synthetic)
    np.testing.assert_allclose(rec.times_s, [0.0, 0.1, 0.2, 0.3], atol=1e-9)
    assert rec.skipped_frames == 1 and rec.source == str(synthetic)
    assert rec.joints.shape == (4, 5, 4, 3) and rec.palm_position.shape == (4, 3)
    np.testing.assert_allclose(rec.palm_position[0], CENTRE * 1e-3)
    np.testing.assert_allclose(np.linalg.norm(rec.palm_normal, axis=1), 1.0)


def test_known_frames_give_known_angles(hand, synthetic):
    traj = leap_trajectory(hand, synthetic, fps=10)  # samples fall on the recording's frames
    assert traj.poses.shape == (4, 21) and traj.fps == 10.0 and traj.source == str(synthetic)
    assert not np.any(traj.clipped)
    space = hand.pose_space
    expected = {"index_flex1": 90.0, "middle_flex2": 45.0, "little_abd": -15.0}
    degrees = np.degrees(traj.poses[:, 3:])
    np.testing.assert_allclose(degrees[0], 0.0, atol=1.0)  # the flat first frame is the default pose
    np.testing.assert_allclose(traj.poses[0, :3], 0.0, atol=1e-9)
    for row in (1, 2, 3):  # finger angles are relative to the palm, so turning the palm leaves them alone
        fingers = {n: degrees[row, space.index(n) - 3] for n in space.names[6:]}
        for name, value in fingers.items():
            assert value == pytest.approx(expected.get(name, 0.0), abs=1.0), (row, name)
    np.testing.assert_allclose(degrees[1, :3], 0.0, atol=1e-6)
    # +30 deg about the device's y (up) is +30 deg about the model's y: palm down, -normal is up
    np.testing.assert_allclose(degrees[2, :3], [0.0, 30.0, 0.0], atol=1e-6)
    first = PALM_DOWN.inv()  # device -> the first frame's palm frame, which is the world here
    turn = (first * TURN * PALM_DOWN).as_euler("xyz", degrees=True)
    np.testing.assert_allclose(degrees[3, :3], turn, atol=1e-6)
    # the palm centre moved by the device displacement seen from the first palm frame, whatever the turn
    keypoints = hand.keypoints(traj.poses)
    names = hand.keypoint_names
    centre = 0.5 * (keypoints[:, names.index("wrist")]
                    + keypoints[:, [names.index(f"{f}1") for f in FINGERS[1:]]].mean(axis=1))
    np.testing.assert_allclose(centre[2] - centre[0], first.apply(MOVE) * 1e-3, atol=1e-9)
    np.testing.assert_allclose(centre[3], centre[0], atol=1e-9)


def test_flexion_towards_the_palm_is_positive_as_in_the_model(hand):
    """hand.xml: the palm faces -y; a positive flexion moves the fingertip that way."""
    space, names = hand.pose_space, hand.keypoint_names
    for f in FINGERS[1:]:
        for dof in ("flex1", "flex2"):
            pose = space.offset({f"{f}_{dof}": 30.0})
            tip = hand.keypoints(pose)[names.index(f"{f}_tip")] - hand.keypoints(space.default)[names.index(f"{f}_tip")]
            assert tip[1] < -0.005, (f, dof, tip)
    spread = hand.keypoints(space.offset({"little_abd": -15.0}))[names.index("little_tip")]
    assert spread[0] < hand.keypoints(space.default)[names.index("little_tip")][0]  # away from the thumb (+x)


def test_resampling_start_frames_and_speed(hand, synthetic):
    assert len(leap_trajectory(hand, synthetic, fps=20).poses) == 7
    half = leap_trajectory(hand, synthetic, fps=20, start=0.05, frames=3, speed=2.0)
    full = leap_trajectory(hand, synthetic, fps=10)
    assert len(half.poses) == 3
    # start=0.05 is halfway to the posed frame; the first sample is the default root pose and the fingers half bent
    assert np.degrees(half.poses[0, hand.pose_space.index("index_flex1")]) == pytest.approx(45.0, abs=0.5)
    np.testing.assert_allclose(half.poses[1:, 6:], full.poses[2:, 6:], atol=1e-6)  # 0.15 s and 0.25 s


@pytest.mark.parametrize("kwargs, argument", [
    ({"start": 0.31}, "start"), ({"start": -0.1}, "start"), ({"frames": 5}, "frames"), ({"frames": 0}, "frames"),
    ({"fps": 0.0}, "fps"), ({"speed": -1.0}, "speed"), ({"frames": 2.5}, "frames"),
])
def test_arguments_the_recording_cannot_meet_are_refused(hand, synthetic, kwargs, argument):
    with pytest.raises(OptionError, match=argument):
        leap_trajectory(hand, synthetic, **{"fps": 10, **kwargs})


def test_a_scene_without_the_hand_dofs_is_refused(synthetic):
    with pytest.raises(SceneError, match="not a hand scene"):
        leap_trajectory(silenv.load_scene("body"), synthetic)


def _malformed(hand):
    flat = _hand_points(hand, False)
    good = _frame(0.0, flat, PALM_DOWN, CENTRE)
    short = json.loads(json.dumps(good))
    short["pointables"][2]["tipPosition"] = [1.0, 2.0]
    word = json.loads(json.dumps(good))
    word["hands"][0]["palmNormal"] = [0.0, "up", 0.0]
    return {
        "not JSON": ("{\"frames\": [", "not JSON"),
        "compressed": ("N4IgLgpgHmIFwG0C6AaEBnCATA", "decompress"),
        "no frames key": (json.dumps([1, 2]), "no \"frames\" list"),
        "empty": (json.dumps({"frames": []}), "no frames"),
        "left hand only": (json.dumps({"frames": [_frame(0.0, flat, PALM_DOWN, CENTRE, "left")]}), "right hand"),
        "short vector": (json.dumps({"frames": [short]}), "frame 0: middle \"tipPosition\" must be 3 numbers"),
        "word": (json.dumps({"frames": [word]}), "frame 0: hand \"palmNormal\" must be a finite number"),
        "no timestamp": (json.dumps({"frames": [{k: v for k, v in good.items() if k != "timestamp"}]}),
                         "\"timestamp\""),
        "time going back": (json.dumps({"frames": [good, _frame(-0.1, flat, PALM_DOWN, CENTRE)]}), "increase"),
    }


def test_malformed_files_raise_input_errors_that_say_what_and_where(tmp_path, hand):
    for case, (text, message) in _malformed(hand).items():
        path = tmp_path / f"{case.replace(' ', '_')}.json"
        path.write_text(text)
        with pytest.raises(InputError, match=message) as info:
            read_leap(path)
        assert str(path) in str(info.value), case
    with pytest.raises(InputError, match="cannot read"):
        read_leap(tmp_path / "missing.json")


# --- the real recordings ------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", REAL)
def test_real_recordings_convert_to_finite_poses_in_bounds(hand, name):
    path = _real(name)
    rec = read_leap(path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        traj = leap_trajectory(hand, path)
    said = [str(w.message) for w in caught if "clipped" in str(w.message)]
    assert len(said) == int(np.any(traj.clipped))  # nothing clipped silently
    space = hand.pose_space
    assert np.all(np.isfinite(traj.poses))
    assert np.all(traj.poses >= space.lower) and np.all(traj.poses <= space.upper)
    assert traj.clipped.shape == (21,) and np.all((traj.clipped >= 0) & (traj.clipped <= 1))
    assert not np.any(traj.clipped[3:6])  # Euler angles never leave their bounds
    duration = rec.times_s[-1]
    assert len(traj.poses) == int(np.floor(duration * 25 + 1e-9)) + 1
    some = _converted(hand, path, fps=30, start=0.5, speed=2.0)
    assert len(some.poses) == int(np.floor((duration - 0.5) * 30 / 2 + 1e-9)) + 1
    assert len(_converted(hand, path, fps=60, start=1.0, frames=12).poses) == 12


def test_grab_closes_to_a_fist(hand):
    traj = _converted(hand, _real("leap_grab.json"))
    for f in FINGERS[1:]:
        flex2 = _deg(hand, traj, f"{f}_flex2")
        assert flex2[0] < 20 and flex2.max() > 40, f


def test_hand_splay_spreads_and_closes_again(hand):
    traj = _converted(hand, _real("leap_HandSplay-110fps.json"))
    spread = _deg(hand, traj, "index_abd") - _deg(hand, traj, "little_abd")
    assert spread.max() - spread.min() > 25
    middle = 0.5 * (spread.max() + spread.min())
    crossings = np.count_nonzero(np.diff(np.sign(spread - middle)))
    assert crossings >= 3  # spread, together, spread again (the recording does it twice)


def _bone_angles(scene, path, fps: float = 25.0) -> tuple[np.ndarray, np.ndarray]:
    """Angles (frames, 5, 3) deg between the model's bones and Leap's, both in their palm frames, and which
    fingers (frames, 5) have no DOF at a bound (clipping makes the model disagree on purpose)."""
    rec = read_leap(path)
    traj = _converted(scene, path, fps=fps)
    names = scene.keypoint_names
    chain = [[names.index(f"{f}{i}") for i in (1, 2, 3)] + [names.index(f"{f}_tip")] for f in FINGERS]
    model = np.diff(scene.keypoints(traj.poses)[:, chain], axis=2)
    model = np.einsum("nfbj,nji->nfbi", model, Rotation.from_euler("xyz", traj.poses[:, 3:6]).as_matrix())
    times = np.arange(len(traj.poses)) / fps

    def at(values: np.ndarray) -> np.ndarray:
        flat = values.reshape(len(rec.times_s), -1)
        return np.stack([np.interp(times, rec.times_s, c) for c in flat.T], axis=1).reshape(-1, *values.shape[1:])

    z = at(rec.palm_direction)
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    y = -at(rec.palm_normal)
    y -= np.sum(y * z, axis=1, keepdims=True) * z
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    palm = np.stack([np.cross(y, z), y, z], axis=-1)
    leap = np.einsum("nfbj,nji->nfbi", np.diff(at(rec.joints), axis=2), palm)
    cos = np.sum(model * leap, axis=-1) / np.linalg.norm(model, axis=-1) / np.linalg.norm(leap, axis=-1)
    space = scene.pose_space
    dofs = np.array([[space.index(f"{f}_{d}") for d in ("abd", "flex1", "flex2")] for f in FINGERS])
    inside = (traj.poses > space.lower + 1e-9) & (traj.poses < space.upper - 1e-9)
    return np.degrees(np.arccos(np.clip(cos, -1, 1))), inside[:, dofs].all(axis=2)


@pytest.mark.parametrize("name", REAL)
def test_model_bones_follow_the_recorded_bones(hand, name):
    """Proximal and middle phalanges (the fitted ones) of the model vs Leap's, in the palm frame.

    Where no DOF of a finger is at a bound the conversion is exact but for what the model cannot do (a bone
    out of the finger's flexion plane): median < 6 deg (measured: up to 5.7), for the thumb < 15 deg (its
    flexion plane must hold its base's oblique y axis; measured up to 10.1). Over all frames the index,
    middle and ring stay within 15 deg (measured up to 4.9); the little finger is clipped most (abduction to
    -52 deg against the model's -20 deg; measured up to 21.9), so it gets 25 deg. The distal phalanx is
    coupled, not fitted: not checked.
    """
    angles, inside = _bone_angles(hand, _real(name))
    fitted = angles[:, :, :2]
    for k, f in enumerate(FINGERS):
        free = fitted[inside[:, k], k]
        if free.size:
            assert np.median(free) < (15 if f == "thumb" else 6), (f, np.median(free))
        assert np.median(fitted[:, k]) < (25 if f == "little" else 15), f


def test_converted_pose_renders_a_silhouette(hand):
    traj = _converted(hand, _real("leap_grab.json"), frames=40)
    renderer = silenv.make_renderer(silenv.load_scene("hand", cameras=1), "fast", (80, 60))
    image = renderer.render(traj.poses[-1])
    assert image.shape == (1, 60, 80) and image.dtype == bool and image.sum() > 50
