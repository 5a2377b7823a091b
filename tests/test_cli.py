import json

import cv2
import pytest

from silenv.cli import main


def test_render_writes_all_cameras_side_by_side(tmp_path):
    out = tmp_path / "hand.png"
    assert main(["render", "--scene", "hand", "--cameras", "3", "--pose", "random", "--resolution", "80x60",
                 "--scale", "2", "--out", str(out)]) == 0
    img = cv2.imread(str(out))
    assert img.shape == (120, 3 * 160 + 2 * 2, 3)
    assert img.max() == 255


def test_render_with_offsets_and_parts(tmp_path):
    out = tmp_path / "body.png"
    assert main(["render", "--scene", "body", "--cameras", "1", "--pose", '{"left_shoulder_abd": 80}', "--parts",
                 "--resolution", "80x60", "--scale", "1", "--out", str(out)]) == 0
    assert cv2.imread(str(out)).shape == (60, 80, 3)


def test_bench_prints_and_writes_records(tmp_path, capsys):
    path = tmp_path / "bench.json"
    assert main(["bench", "--backends", "raycast", "--scenes", "hand", "--resolutions", "80x60", "--cameras", "1",
                 "--batches", "4", "--poses", "4", "--seconds", "0.05", "--agreement-poses", "0",
                 "--tracking-frames", "0", "--env-seconds", "0", "--quiet", "--json", str(path)]) == 0
    assert "images/s" in capsys.readouterr().out
    machine, rec = json.loads(path.read_text())
    assert machine["kind"] == "machine" and "cores" in machine["description"]
    for key in ("kind", "backend", "scene", "width", "height", "cameras", "batch", "silhouettes_per_s"):
        assert key in rec
    assert rec["silhouettes_per_s"] > 0 and rec["batch"] == 4 and "iou_vs_mujoco" not in rec  # no mujoco here


def test_bad_input_exits_with_a_message(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["render", "--scene", "dog", "--out", str(tmp_path / "x.png")])
    assert exc.value.code == 2
    assert "unknown scene 'dog'" in capsys.readouterr().err


def test_a_user_mistake_is_one_line_and_a_bug_is_a_traceback(tmp_path, capsys, monkeypatch):
    with pytest.raises(SystemExit) as exc:
        main(["track", "--scene", "hand", "--budget", "0", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("silenv track: error: --budget (run setting 'renders_per_frame') must be a whole number")
    assert err.count("\n") == 1  # one line, no traceback

    import silenv.cli.commands

    def broken(args):
        raise KeyError("a bug")

    monkeypatch.setattr(silenv.cli.commands, "_cmd_track", broken)  # the parser picks the command up by name
    with pytest.raises(KeyError, match="a bug"):  # not turned into exit status 2: its traceback shows
        main(["track", "--out", str(tmp_path / "y")])


def test_the_package_lists_what_it_loads_lazily():
    import silenv

    assert sorted(silenv.__all__) == sorted(silenv._WHERE)
    for name in silenv.__all__:
        assert getattr(silenv, name) is not None
    with pytest.raises(AttributeError, match="has no attribute 'Trackr'"):
        silenv.Trackr  # noqa: B018


def test_a_call_in_the_wrong_state_is_the_command_line_s_bug(tmp_path, monkeypatch):
    import silenv.cli.commands
    from silenv.core.exceptions import UsageError

    def misuses(args):
        raise UsageError("call start() first")

    monkeypatch.setattr(silenv.cli.commands, "_cmd_track", misuses)
    with pytest.raises(UsageError):  # a traceback, not "error:" and exit 2
        main(["track", "--out", str(tmp_path / "y")])


def test_submodules_are_attributes_of_the_package():
    import silenv

    assert silenv.model.scene.load_scene is silenv.load_scene and silenv.tracking.measures.make_error


def test_an_unknown_flag_is_refused_by_its_command_naming_the_flag_meant(capsys):
    """The command's usage, not the top level's, and the flag of a run setting spelt as in sweep files."""
    for argv, meant in [(["track", "--renders-per-frame", "50"], " (did you mean --budget?)"),
                        (["track", "--framez", "5"], " (did you mean --frames?)"), (["track", "--zzzz"], ""),
                        (["track", "--version"], " (--version goes before the command: silenv --version)")]:
        with pytest.raises(SystemExit) as stop:
            main(argv)
        err = capsys.readouterr().err
        assert stop.value.code == 2 and err.startswith("usage: silenv track")
        assert err.rstrip().endswith(f"silenv track: error: unrecognized arguments: {' '.join(argv[1:])}{meant}")

    with pytest.raises(SystemExit):
        main(["--bogus", "track"])  # before the command: the top level's usage and message
    err = capsys.readouterr().err
    assert err.startswith("usage: silenv [-h]")
    assert err.rstrip().endswith("silenv: error: unrecognized arguments: --bogus")
