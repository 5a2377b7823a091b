"""Real motion through every door: silenv track --leap/--bvh, RunConfig, gym.make(sequence=...), the truth."""

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

from silenv.cli import main
from silenv.core.data import data_root
from silenv.core.exceptions import OptionError
from silenv.tracking.build import build
from silenv.tracking.config import RunConfig

DATA = data_root()


def _data(relative: str) -> str:
    if DATA is None or not (DATA / relative).is_file():
        pytest.skip(f"shared data file {relative} is absent (set SILENV_DATA)")
    return str(DATA / relative)


GRAB = "hand/leap_grab.json"
WAVE = "mocap/cmu_13_26_direct_traffic_wave.bvh"


def test_track_leap_starts_at_the_time_asked_and_resamples(tmp_path, capsys):
    path = _data(GRAB)
    out = tmp_path / "run"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the clipping warning is the converter's (tests/test_leap.py)
        assert main(["track", "--leap", path, "--start", "1.0", "--frames", "5", "--fps", "20", "--budget", "60",
                     "--no-video", "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 5 and summary["sequence"] == "leap:leap_grab"
    assert summary["config"]["sequence"] == f"leap:{path}" and summary["config"]["start_s"] == 1.0
    assert summary["truth_clipped"]  # the grab leaves the model's bounds; the summary says where
    assert "moving_dofs" in summary and summary["mean_moving_dof_error_deg"] >= 0


def test_track_refuses_two_motions_at_once(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["track", "--sequence", "flexion", "--leap", "x.json", "--out", str(tmp_path / "x")])
    assert "give one of --sequence, --bvh, --leap, --masks and --video" in capsys.readouterr().err


def test_a_recording_plays_from_start_s_as_the_same_truth_shifted():
    path = _data(WAVE)
    base = RunConfig(scene="body", cameras=1, resolution="40x30", sequence=f"bvh:{path}", fps=10, frames=6)
    later = build(base.replace(start_s=0.3)).sequence
    whole = build(base.replace(frames=9)).sequence
    np.testing.assert_allclose(later.truth(0)[6:], whole.truth(3)[6:], atol=1e-9)  # joint angles; root re-anchored
    assert whole.name == "bvh:cmu_13_26_direct_traffic_wave"


def test_gym_make_tracks_a_recording():
    path = _data(GRAB)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make("silenv/HandTracking-v0", sequence=f"leap:{path}", frames=4, cameras=1, renders_per_frame=20)
    obs, info = env.reset(seed=0)
    assert obs["target"].shape[0] == 1 and obs["target"].any()
    assert env.unwrapped.sequence.n_frames == 4


def test_a_recording_that_is_not_a_file_is_named(tmp_path):
    with pytest.raises(OptionError, match="names no file"):
        build(RunConfig(sequence="leap:", frames=2))
    with pytest.raises(Exception, match="no-such.json"):
        build(RunConfig(sequence=f"leap:{tmp_path / 'no-such.json'}", frames=2))


def test_bvh_picks_the_body_and_frames_all_plays_to_the_end(tmp_path):
    from silenv.cli.commands import build_parser
    from silenv.cli.flags import track_config

    path = _data(WAVE)
    config = track_config(build_parser().parse_args(["track", "--bvh", path, "--frames", "all", "--fps", "2"]))
    assert config.scene == "body" and config.frames is None
    whole = build(config.replace(cameras=1, resolution="40x30")).sequence
    assert whole.n_frames == 51  # 25.2 s at 2 Hz, both ends included
    leap = track_config(build_parser().parse_args(["track", "--leap", "x.json", "--scene", "hand"]))
    assert leap.scene == "hand"
