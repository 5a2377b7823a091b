"""Runs people can trust: outputs checked before work, clean interruption, guards, named errors, fuzzing."""

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import silenv.optimizers as optimizers
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import silenv
from silenv.cli import main
from silenv.core.exceptions import InputError, OptionError, SilenvError
from silenv.core.limits import CostWarning
from silenv.learning.env import SilhouetteTrackingEnv
from silenv.model.cameras import Camera, CameraRig
from silenv.tracking.build import build
from silenv.tracking.config import RunConfig
from silenv.tracking.measures import make_error

QUICK = ["--frames", "3", "--budget", "60", "--quiet", "--no-video"]


def _fails(argv, capsys, fragment):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and fragment in err and "Traceback" not in err, err
    return err


# --- outputs: checked before any work, never mixed ---------------------------------------------------------
def test_outputs_that_cannot_be_written_are_refused_before_any_work(tmp_path, capsys, monkeypatch):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")

    def tracked(*args, **kwargs):
        raise AssertionError("a refused output must be refused before any tracking")

    monkeypatch.setattr("silenv.tracking.tracker.BaseTracker.run", tracked)
    _fails(["track", *QUICK, "--out", str(a_file)], capsys, "is a file, not a folder")
    _fails(["track", *QUICK, "--out", str(a_file / "run")], capsys, f"is under {a_file}, which is a file")
    _fails(["render", "--out", str(a_file / "x.png")], capsys, "which is a file, not a folder")
    _fails(["bench", "--quiet", "--json", str(a_file / "b.json")], capsys, "which is a file, not a folder")
    _fails(["bench", "--quiet", "--markdown", str(tmp_path)], capsys, "is a folder; give a file name")
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p) == locked else real_access(p, mode))
    _fails(["track", *QUICK, "--out", str(locked / "run")], capsys, f"cannot write in {locked} (no permission)")
    assert not any(tmp_path.glob("**/metrics.csv"))


def test_a_second_run_into_one_folder_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["track", "--frames", "3", "--budget", "60", "--quiet", "--out", str(out)]) == 0
    assert (out / "video.mp4").exists()
    _fails(["track", *QUICK, "--out", str(out)], capsys,
           "already holds a run (angles.png, error.png, metrics.csv, report.html, summary.json")
    (out / "notes.txt").write_text("mine")
    assert main(["track", *QUICK, "--sequence", "abduction", "--overwrite", "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    # no stale video, the user's file kept
    assert names == {"metrics.csv", "summary.json", "error.png", "angles.png", "report.html", "notes.txt"}
    assert json.loads((out / "summary.json").read_text())["sequence"] == "abduction"


def test_files_appear_whole_or_not_at_all(tmp_path):
    from silenv.output.files import atomic_path, write_text_atomic

    target = tmp_path / "summary.json"
    write_text_atomic(target, "old")
    with pytest.raises(RuntimeError, match="killed"), atomic_path(target) as temp:
        temp.write_text("half of the new")
        raise RuntimeError("killed while writing")
    assert target.read_text() == "old" and list(tmp_path.iterdir()) == [target]


# --- interruption ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["ctrl-c", "sigterm"])
def test_an_interrupted_run_keeps_the_frames_done(tmp_path, sig, code):
    out = tmp_path / "run"
    # 200 frames on the wall clock at 25 Hz: 8 s of tracking whatever the machine's speed; the signal comes once
    # the progress bar has shown a few frames done (read from its output: an event, not a guess of time)
    child = subprocess.Popen([sys.executable, "-m", "silenv", "track", "--frames", "200", "--realtime-hz", "25",
                              "--no-video", "--out", str(out)], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    seen = bytearray()
    assert child.stderr is not None
    while not re.search(rb" ([5-9]|\d\d+)/200 ", bytes(seen)):
        chunk = os.read(child.stderr.fileno(), 4096)
        assert chunk, f"the run ended before it was interrupted: {seen.decode(errors='replace')[-500:]}"
        seen += chunk
    child.send_signal(sig)
    err = seen.decode(errors="replace") + child.communicate(timeout=120)[1].decode(errors="replace")
    assert child.returncode == code, err
    assert "Traceback" not in err and "interrupted after" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and 0 < summary["frames"] < 200 == summary["frames_in_sequence"]
    rows = (out / "metrics.csv").read_text().splitlines()
    assert len(rows) == summary["frames"] + 1 and (out / "angles.png").stat().st_size > 1000


def test_the_tracker_returns_what_it_did_when_interrupted(monkeypatch):
    run = build(frames=6, renders_per_frame=60)
    calls = {"n": 0}
    real = run.tracker.search.run_frame

    def interrupt_on_the_fourth(session):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        real(session)

    monkeypatch.setattr(run.tracker.search, "run_frame", interrupt_on_the_fourth)
    result = run.track()
    assert result.interrupted and len(result.records) == 3
    assert result.summary()["interrupted"] is True and result.summary()["frames"] == 3


# --- guards and limits --------------------------------------------------------------------------------------
def test_hangs_and_huge_allocations_are_refused_with_the_number(capsys):
    _fails(["track", "--fps", "inf", "--quiet"], capsys, "--fps (run setting 'fps') must be a finite number")
    _fails(["track", "--optimizer", "random-search", "--budget", "1000000000000", "--quiet"], capsys,
           "--budget (run setting 'renders_per_frame') must be a whole number from 1 to 1,000,000")
    _fails(["bench", "--poses", "100000000", "--quiet"], capsys, "benchmark poses and their images would take")
    err = _fails(["track", "--frames", "100000000", "--quiet"], capsys, "100,000,000 frames of 'flexion'")
    assert "above silenv's limit of 8.0 GiB (SILENV_MEMORY_LIMIT_GB); track fewer frames (--frames)" in err
    _fails(["track", "--resolution", "8000x6000", "--quiet"], capsys, "above silenv's limit of 16,777,216")
    with pytest.warns(CostWarning, match="4000x3000 has 2,500 times the pixels of 80x60"):
        silenv.make_renderer(silenv.load_scene("hand"), resolution=(4000, 3000))


def test_the_memory_limit_is_the_environment_s(monkeypatch):
    monkeypatch.setenv("SILENV_MEMORY_LIMIT_GB", "0.0001")
    with pytest.raises(OptionError, match="above silenv's limit of 0.0 GiB"):
        build(frames=60)
    monkeypatch.setenv("SILENV_MEMORY_LIMIT_GB", "lots")
    with pytest.raises(OptionError, match="SILENV_MEMORY_LIMIT_GB must be a number of GiB, got 'lots'"):
        build(frames=2)


# --- no silent nonsense -------------------------------------------------------------------------------------
def test_an_object_no_camera_sees_is_an_error_at_start(tmp_path, capsys):
    scene = silenv.load_scene("hand", cameras=1)
    away = Camera.look_at("away", eye=(0.0, -0.4, 0.08), target=(0.0, -1.0, 0.08), width=160, height=120,
                          fovy_deg=40)
    CameraRig([scene.cameras[0], away]).save(tmp_path / "away.yaml")
    _fails(["track", "--cameras", str(tmp_path / "away.yaml"), *QUICK, "--out", str(tmp_path / "r")], capsys,
           "the first frame shows no object in camera(s) ['away']: the object is behind the camera or off the image")
    assert not (tmp_path / "r").exists()  # refused before the run folder is made


def test_frames_where_a_camera_loses_the_object_are_flagged():
    run = build(frames=3, renders_per_frame=60)
    blank = np.zeros(run.model.image_shape, bool)
    blank[0] = run.sequence.target(1)[0]  # camera 2 sees nothing in frame 1
    original = run.sequence.target
    run.sequence.target = lambda frame: blank if frame == 1 else original(frame)  # type: ignore[method-assign]
    result = run.track()
    assert [r.empty_cameras for r in result.records] == [0, 1, 0]
    assert result.summary()["frames_with_empty_target"] == 1


@pytest.mark.parametrize("target, shown", [
    (lambda t: t.astype(np.uint8) * 200, "got values 0, 200"),
    (lambda t: np.where(t, 0.5, 0.0), "got values 0, 0.5"),
    (lambda t: np.where(t, np.nan, 0.0), "got values 0, nan"),
    (lambda t: -t.astype(np.int8), "got values -1, 0"),
])
def test_targets_must_be_binary(target, shown):
    renderer = silenv.make_renderer(silenv.load_scene("hand", cameras=2), resolution=(80, 60))
    clean = renderer.render(renderer.scene.pose_space.default)
    objective = silenv.Objective(renderer)
    with pytest.raises(InputError, match=f"must be binary \\(bool, 0/1 or 0/255\\), {shown}"):
        objective.set_target(target(clean))
    objective.set_target(clean.astype(np.uint8) * 255)  # 0/255 masks are fine
    assert objective.evaluate(renderer.scene.pose_space.default) == 0


def test_measures_are_defined_on_empty_and_full_images():
    full, empty = np.ones((1, 6, 8), bool), np.zeros((1, 6, 8), bool)
    chamfer = make_error("chamfer")
    assert 0 < chamfer.score(empty[None], chamfer.prepare(full))[0] < 1000  # finite: beyond the image is background
    assert chamfer.score(full[None], chamfer.prepare(full))[0] == 0
    assert make_error("iou").score(empty[None], empty)[0] == 0.0  # both empty: full agreement
    assert make_error("iou").score(full[None], empty)[0] == 1.0
    assert make_error("normalized").score(full[None], empty)[0] == 48  # divided by max(target pixels, 1)


# --- names in messages --------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv, fragment", [
    (["track", "--fps", "nan"], "--fps (run setting 'fps') must be a finite number or null, got nan"),
    (["track", "--speed", "inf"], "--speed (run setting 'speed') must be a finite number"),
    (["track", "--init-noise", "nan"], "--init-noise (run setting 'init_noise') must be a finite number"),
    (["track", "--realtime-hz", "nan"], "--realtime-hz (run setting 'realtime_hz')"),
    (["track", "--optimizer", "cma-es", "--options", '{"sigma": NaN}'], "cma-es: option 'sigma' must be a positive"),
    (["track", "--optimizer", "pso", "--options", '{"particles": 2.5}'], "option 'particles' must be a whole number"),
    (["track", "--optimizer", "cma-es", "--options", '{"popsize": true}'], "option 'popsize' must be a whole number"),
    (["track", "--cameras", ""], "--cameras (run setting 'cameras') must be 1, 2 or 3"),
    (["track", "--options", "{bad"], "argument --options: not JSON"),
    (["track", "--options", "[1]"], "argument --options: must be a JSON object"),
    (["track", "--noise", "loud"], "unknown noise level 'loud'"),
    (["track", "--noise", '{"boundery": 1}'], "unknown noise setting(s) ['boundery']"),
    (["track", "--sequence", "dance"], "unknown sequence 'dance' for scene 'hand'"),
    (["track", "--scene", "dog"], "unknown scene 'dog'"),
    (["track", "--resolution", "80 by 60"], "resolution '80 by 60' is not of the form WIDTHxHEIGHT"),
    (["track", "--frames", "0"], "--frames (run setting 'frames') must be a whole number of at least 1"),
    (["track", "--seed", "-1"], "--seed (run setting 'seed') must be a whole number of at least 0"),
    (["render", "--pose", "[1, 2]", "--out", "x.png"], "a pose has 21 DOFs"),
    (["render", "--pose", "{nope", "--out", "x.png"], "--pose must be 'default', 'random', a JSON list"),
    (["bench", "--batches", "0", "--quiet"], "argument --batches: must be whole numbers of at least 1"),
    (["bench", "--cameras", "a", "--quiet"], "argument --cameras: must be comma-separated whole numbers"),
    (["render", "--scale", "0", "--out", "x.png"], "argument --scale: must be from 1 to 16"),
    (["render", "--pose", '"abc"', "--out", "x.png"], "a pose is 21 numbers"),
    (["render", "--pose", '{"index_flex1": "a"}', "--out", "x.png"], "the offset of 'index_flex1' must be a number"),
    (["track", "--motion-prior", "2"], "--motion-prior (run setting 'motion_prior') must be null or a damping"),
    (["track", "--world-shape", '{"scale": "big"}'], "shape parameter 'scale' must be a scale from 0.1 to 10, got "
                                                     "'big'"),
    (["track", "--model-shape", '{"scale": 1e9}'], "shape parameter 'scale' must be a scale from 0.1 to 10, got "
                                                   "1000000000.0"),
    (["track", "--fps", "2.2e-308"], "--fps (run setting 'fps') must be a number from 0.01 to 10000"),  # fuzz found
    (["track", "--speed", "1e300"], "--speed (run setting 'speed') must be a number from 0.001 to 1000"),
    (["track", "--backend", "gl"], "argument --backend: invalid choice: 'gl' (choose from 'auto', 'fast'"),
    (["track", "--options", '{"seed": 3}'], "names ['seed'], which are run settings of their own"),
    (["track", "--cameras", "\u00b3"], "unknown camera(s) ['\u00b3']"),  # a superscript digit is a name, not a count
    (["track", "--resolution", "4x3"], "resolution 4x3 is too small: at least 8 pixels a side"),
    (["track", "--noise", "extreme"], "unknown noise level 'extreme'"),
    (["render", "--out", "picture"], "give a file name ending in .png or .jpg"),
    (["render", "--seed", "-1", "--out", "x.png"], "argument --seed: must be a whole number of at least 0, got -1"),
])
def test_bad_input_names_the_argument(argv, fragment, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _fails([*argv, *(["--out", str(tmp_path / "r"), "--quiet"] if argv[0] == "track" else [])], capsys, fragment)


def test_a_scene_description_without_its_mjcf_is_named(tmp_path, capsys):
    (tmp_path / "s.json").write_text('{"name": "s"}')
    _fails(["track", "--scene", str(tmp_path / "s.json"), "--quiet", "--out", str(tmp_path / "r")], capsys,
           'has no "mjcf" entry naming its MJCF file')


def test_noise_takes_the_json_the_readme_offers(tmp_path):
    out = tmp_path / "r"
    assert main(["track", *QUICK, "--noise", '{"boundary": 1, "salt_pepper": 0.01}', "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["config"]["noise"] == {"boundary": 1, "salt_pepper": 0.01}


# --- fuzzing ------------------------------------------------------------------------------------------------
_NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**15, 10**15), st.booleans(),
                     st.none(), st.text(max_size=3))
_FIELDS = {"frames": _NUMBERS, "fps": _NUMBERS, "speed": _NUMBERS, "renders_per_frame": _NUMBERS,
           "realtime_hz": _NUMBERS, "init_noise": _NUMBERS, "seed": _NUMBERS, "cameras": _NUMBERS,
           "resolution": st.one_of(st.text(max_size=10), _NUMBERS), "noise": st.one_of(st.text(max_size=6), _NUMBERS)}


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(_FIELDS)).flatmap(lambda f: st.tuples(st.just(f), _FIELDS[f])))
def test_fuzz_run_settings_are_accepted_or_refused_by_name(field_value):
    field, value = field_value
    try:
        config = RunConfig().replace(**{field: value})
    except SilenvError as exc:
        assert field in str(exc) or "resolution" in str(exc), str(exc)
        return
    try:  # accepted: building the run either works or says what is wrong with the setting
        build(config)
    except SilenvError as exc:
        assert field in str(exc) or field == "cameras" or field == "noise", str(exc)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(["pso", "cma-es", "random-search", "hierarchical-greedy", "nelder-mead"]),
       st.dictionaries(st.sampled_from(["particles", "spread", "c1", "c2", "sigma", "popsize", "batch", "fraction",
                                        "step_scale", "min_step", "refine", "probe", "initial_step", "xatol"]),
                       _NUMBERS, max_size=2))
def test_fuzz_optimizer_options_are_accepted_or_refused_by_name(name, options):
    try:
        optimizers.make(name, **options)
    except OptionError as exc:
        assert any(key in str(exc) for key in options) or "constriction" in str(exc), str(exc)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.sampled_from(["--frames", "--fps", "--speed", "--budget", "--init-noise", "--seed",
                                 "--realtime-hz", "--resolution", "--cameras", "--noise", "--error", "--backend"]),
                min_size=1, max_size=2, unique=True),
       st.lists(st.sampled_from(["0", "-1", "nan", "inf", "1e30", "2.5", "", "x", "{}", "3", "80x60"]), min_size=2,
                max_size=2))
def test_fuzz_the_track_command_never_shows_a_traceback(tmp_path_factory, capsys, flags, values):
    argv = ["track", "--quiet", "--no-video", "--frames", "1", "--budget", "60"]
    for flag, value in zip(flags, values, strict=False):
        argv += [flag, value]
    out = tmp_path_factory.mktemp("fuzz")
    try:
        status = main([*argv, "--out", str(out / "r"), "--overwrite"])
    except SystemExit as exc:
        status = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert status in (0, 2), (argv, status, err)
    if status == 2:  # one line saying what is wrong (argparse puts its usage above it)
        assert err.strip().splitlines()[-1].startswith("silenv track: error: "), err
    else:
        assert json.loads((out / "r" / "summary.json").read_text())["frames"] >= 1


def test_the_last_bad_inputs_are_refused_saying_what_and_how(tmp_path, capsys):
    binary = tmp_path / "config.json"
    binary.write_bytes(bytes(range(256)))
    _fails(["track", "--config", str(binary), *QUICK, "--out", str(tmp_path / "r")], capsys, "is not text (UTF-8)")
    newer = tmp_path / "summary.json"
    newer.write_text(json.dumps({"silenv_version": "9.0", "config": {**RunConfig().to_dict(), "warp": 1}}))
    _fails(["track", "--config", str(newer), *QUICK, "--out", str(tmp_path / "r")], capsys,
           f"{newer} was written by silenv 9.0, which has run setting(s) ['warp'] that silenv")
    scene = silenv.load_scene("hand")
    for cameras in (2.5, None, object()):
        with pytest.raises(silenv.SceneError, match="cameras must be 1, 2, 3, camera names"):
            silenv.load_scene("hand", cameras=cameras)
    with pytest.raises(silenv.OptionError, match="an optimiser is a name .* got None"):
        optimizers.make(None)
    with pytest.raises(silenv.OptionError, match=r"n \(poses to draw\) must be a whole number of at least 0, got -1"):
        scene.pose_space.sample(np.random.default_rng(0), n=-1)
    with pytest.raises(silenv.OptionError, match=r"resolution must be \(width, height\) in whole pixels"):
        silenv.make_renderer(scene, resolution=(40.7, 30.2))
    renderer = silenv.make_renderer(scene, resolution=(40, 30))
    with pytest.raises(silenv.PoseError, match="got complex numbers"):
        renderer.render(scene.pose_space.default + 1j)
    for bad, fragment in (({"cameras": 0}, "'cameras' must be at least 1"), ({"noise": "extreme"}, "noise level"),
                               ({"optimizer": "nope"}, "unknown optimiser 'nope'"),
                               ({"scene": "nope"}, "unknown scene 'nope'"),
                               ({"optimizer": "foo:bar"}, "a tracker plug-in's KIND:ARGUMENT (learned:, sb3:)")):
        with pytest.raises(silenv.OptionError, match=re.escape(fragment)):
            RunConfig(**bad)  # refused when the description is made, not at build


def test_a_calibration_whose_matrix_data_does_not_fill_it_is_named(tmp_path):
    path = tmp_path / "calibration.yaml"
    CameraRig([Camera.look_at("front", (0, -1, 0.3), (0, 0, 0.3), 80, 60, fovy_deg=45)]).save(path)
    text = path.read_text()
    broken = re.sub(r"(camera_matrix: !!opencv-matrix\s+rows: )3", r"\g<1>4", text, count=1)
    assert broken != text
    path.write_text(broken)
    with pytest.raises(silenv.CalibrationError, match="a matrix of the calibration cannot be read"):
        CameraRig.load(path)


def test_a_pose_the_cameras_cannot_see_is_warned_about_when_rendered(tmp_path, capsys):
    away = tmp_path / "away.yaml"  # a camera that looks away from the hand: the hand is behind it
    CameraRig([Camera.look_at("away", (0.0, -1.0, 0.3), (0.0, -2.0, 0.3), 80, 60, fovy_deg=45)]).save(away)
    assert main(["render", "--cameras", str(away), "--out", str(tmp_path / "behind.png")]) == 0
    assert "camera(s) ['away'] see nothing of the object in this pose" in capsys.readouterr().err


def test_a_failed_reset_leaves_no_episode_to_step_in():
    env = SilhouetteTrackingEnv(frames=3, resolution="40x30")
    env.reset(seed=0)
    with pytest.raises(silenv.PoseError):
        env.reset(options={"initial_pose": np.full(21, np.nan)})
    with pytest.raises(silenv.UsageError, match="the last reset\\(\\) failed"):
        env.step(np.zeros(21))
    env.reset(seed=0)
    env.step(np.zeros(21))
    with pytest.raises(silenv.PoseError, match="complex"):
        env.step(np.zeros(21) + 1j)
