"""The run folder people read: metrics.csv and summary.json as documented, H.264 video, plots, report.html."""

import csv
import html
import json
import re
import subprocess
import sys
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

import silenv
from silenv.cli.commands import build_parser, main
from silenv.cli.flags import TRACK_FLAGS
from silenv.core.exceptions import OutputError
from silenv.output import glossary
from silenv.output.report import moving_dofs, video_scale, write_report
from silenv.output.video import h264_writer, write_h264
from silenv.output.visualize import BOTH, INPUT_ONLY, MODEL_ONLY, ComparisonView
from silenv.tracking.build import build
from silenv.tracking.config import RunConfig

README = Path(__file__).parent.parent / "README.md"


@pytest.fixture(scope="module")
def flexion_run(tmp_path_factory):
    """A short ground-truth run of the main job, written to a folder."""
    run = build(frames=8, renders_per_frame=60)
    result = run.track()
    out = tmp_path_factory.mktemp("run")
    return run, result, write_report(result, run.model, out), out


def _flatten(summary: dict) -> list[str]:
    return list(summary) + [f"config.{k}" for k in summary.get("config", {})]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_every_column_and_key_written_is_documented_and_every_documented_one_is_written(flexion_run):
    _, _, written, _ = flexion_run
    header = _rows(written["metrics"])[0].keys()
    summary = json.loads(written["summary"].read_text())
    assert glossary.undocumented("metrics.csv", list(header)) == []
    assert glossary.undocumented("summary.json", _flatten(summary)) == []
    # no entry documents a column or key that a ground-truth run does not write (but those of recordings)
    assert [e.name for e in glossary.METRICS_COLUMNS if not any(e.matches(h) for h in header)] == []
    assert [e.name for e in glossary.SUMMARY_KEYS if not any(e.matches(k) for k in _flatten(summary))] \
        == ["truth_clipped", *_HOOK_AND_INIT_KEYS]
    assert [e.name for e in glossary.CONFIG_FIELDS] == RunConfig.fields()


_HOOK_AND_INIT_KEYS = ["init_renders", "init_seconds", "init_iou", "init_pixel_error", "init_shape",
                       "recovery_attempts", "recovery_successes", "frozen_share"]


def test_the_keys_of_initialisation_recovery_and_frame_differences_are_written_and_documented():
    result = build(RunConfig(frames=3, init="auto", init_renders=300, recovery=True, frame_differences=True)).track()
    summary = json.loads(json.dumps(result.summary()))
    assert set(_HOOK_AND_INIT_KEYS) <= set(summary)
    assert glossary.undocumented("summary.json", _flatten(summary)) == []


def test_metrics_csv_holds_the_tracked_and_true_poses_and_their_errors(flexion_run):
    _, result, written, _ = flexion_run
    rows = _rows(written["metrics"])
    assert [int(r["frame"]) for r in rows] == list(range(8))
    space = result.scene.pose_space
    i = space.names.index("index_flex1")
    tracked = np.array([float(r["pose_deg_index_flex1"]) for r in rows])
    true = np.array([float(r["true_deg_index_flex1"]) for r in rows])
    np.testing.assert_allclose(tracked, np.degrees(result.poses[:, i]), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(true, np.degrees(result.truths[:, i]), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose([float(r["err_deg_index_flex1"]) for r in rows], np.abs(tracked - true), atol=1e-3)
    np.testing.assert_allclose([float(r["pose_mm_root_tx"]) for r in rows], 1000 * result.poses[:, 0], atol=1e-3)
    # the default measure is the XOR count: error and pixel_error agree; the IoU is the record's
    assert [float(r["error"]) for r in rows] == [float(r["pixel_error"]) for r in rows]
    assert [float(r["iou"]) for r in rows] == pytest.approx(result.ious.tolist(), abs=1e-6)


def test_pixel_error_is_the_xor_count_whatever_the_measure():
    run = build(frames=6, renders_per_frame=60, error="normalized")
    result = run.track()
    assert sum(rec.pixel_error for rec in result.records) > 0
    for rec in result.records:  # normalized: the XOR count over the target's pixels
        assert rec.error == pytest.approx(rec.pixel_error / run.sequence.target(rec.frame).sum())


def test_the_preset_is_recorded_by_name_when_the_options_are_a_preset():
    def preset(**kw):
        return build(**{"frames": 1, "renders_per_frame": 60, **kw}).track().summary()["preset"]

    assert preset() == "paper"  # hierarchical-greedy's defaults are the paper's
    assert preset(preset="fast") == "fast"
    assert preset(optimizer_options={"refine": True}) is None  # matches no preset
    assert preset(optimizer="cma-es", renders_per_frame=200) is None  # an optimiser without presets


def test_summary_documents_the_loss_threshold_and_skipped_frames(flexion_run):
    summary = json.loads(flexion_run[2]["summary"].read_text())
    assert summary["loss_iou"] == 0.5 and summary["skipped_frames"] == 0
    assert summary["silenv_version"] == silenv.__version__
    assert summary["mean_pixel_error"] == pytest.approx(np.mean([r.pixel_error for r in flexion_run[1].records]))


def _video_meta(path: Path) -> tuple[dict, list[np.ndarray]]:
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    frames = [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in reader]
    return meta, frames


def test_the_video_is_h264_at_the_sequence_rate_one_labelled_picture_per_frame(flexion_run):
    run, result, written, _ = flexion_run
    meta, frames = _video_meta(written["video"])
    assert meta["codec"] == "h264" and meta["fps"] == run.sequence.fps == 25.0
    assert len(frames) == len(result.records) == 8
    view = ComparisonView(run.model.rig.names, (60, 80), video_scale(80))
    w, h = meta["size"]
    assert w % 16 == 0 and h % 16 == 0 and w >= view.shape[1] and h >= view.shape[0]
    first = frames[0][: view.shape[0], : view.shape[1]].astype(int)
    expected = view.draw(run.sequence.target(0), run.model.render(result.records[0].pose)).astype(int)
    body = (slice(20, None), slice(None))  # below the caption line, which changes per frame
    assert np.abs(first[body] - expected[body]).mean() < 3  # the same picture, up to H.264's loss
    title = frames[0][:20].astype(int)  # the caption line: text on the background, drawn per frame
    assert title.std() > 10 and np.abs(frames[0][:20].astype(int) - frames[-1][:20].astype(int)).max() > 50


def test_the_comparison_view_labels_cameras_columns_and_colours():
    target = np.zeros((2, 6, 8), bool)
    model = np.zeros((2, 6, 8), bool)
    target[0, 1:3, 1:3] = True
    model[0, 2:4, 2:4] = True
    view = ComparisonView(["front", "side"], (6, 8), scale=3)
    img = view.draw(target, model, "frame 3")
    overlay = img[view.cell(0, "overlay")]
    assert overlay.shape == (18, 24, 3)
    assert tuple(overlay[2 * 3, 2 * 3]) == BOTH and tuple(overlay[1 * 3, 1 * 3]) == INPUT_ONLY
    assert tuple(overlay[3 * 3, 3 * 3]) == MODEL_ONLY and tuple(overlay[0, 0]) == (0, 0, 0)
    np.testing.assert_array_equal(img[view.cell(1, "model")], 0)  # the side camera sees nothing here
    blank = view.draw(target, model)
    assert (img != blank).any() and not (img[20:] != blank[20:]).any()  # the caption changes the top line only
    with pytest.raises(ValueError, match="2 cameras"):
        view.draw(target[:1], model[:1])


def test_a_failed_video_leaves_no_file(tmp_path):
    path = tmp_path / "v.mp4"
    with pytest.raises(ValueError, match="uint8 of shape"), h264_writer(path, (32, 32, 3), 10) as send:
        send(np.zeros((32, 32, 3), np.uint8))
        send(np.zeros((16, 16, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(OutputError, match="frames per second"):
        write_h264(path, [np.zeros((8, 8, 3), np.uint8)], fps=0)
    with pytest.raises(OutputError, match="no frames"):
        write_h264(path, [], fps=10)
    assert write_h264(path, [np.full((30, 50, 3), 200, np.uint8)] * 3, fps=10) == path
    meta, frames = _video_meta(path)
    assert meta["size"] == (64, 32) and len(frames) == 3 and abs(int(frames[1][10, 10, 0]) - 200) < 4


def test_only_moving_dofs_are_plotted_and_the_still_ones_are_listed(flexion_run):
    _, result, written, out = flexion_run
    moving, still = moving_dofs(result)
    names = result.scene.pose_space.names
    assert "index_flex1" in [names[i] for i in moving]
    assert {"root_tx", "root_rx", "thumb_abd"} <= {names[i] for i in still}
    page = written["report"].read_text()
    assert "Still (not drawn" in page and all(f"<code>{names[i]}</code>" in page for i in still)
    assert written["angles"].name == "angles.png" and written["errors"].name == "error.png"


def test_a_run_where_nothing_moves_draws_no_dof_plot(tmp_path):
    run = build(sequence="static", frames=3, renders_per_frame=60)
    written = write_report(run.track(), run.model, tmp_path, video=False)
    assert "angles" not in written and not (tmp_path / "angles.png").exists()
    page = written["report"].read_text()
    assert "no DOF moves in this run" in page and "No video: it was turned off" in page


def test_the_report_page_is_self_contained_and_links_the_run_files(flexion_run):
    _, _, written, out = flexion_run
    page = written["report"].read_text()
    assert re.findall(r"<script\b[^>]*\bsrc=", page) == []  # every script inline (plotly.js among them)
    page = re.sub(r"<script\b[^>]*>.*?</script>", "", page, flags=re.S)  # the markup, without plotly.js's text
    assert not re.search(r"(src|href)=\"(https?:)?//", page)  # nothing fetched from a network
    sources = re.findall(r'<img src="([^"]+)"', page)
    assert len(sources) == 1 and all(s.startswith("data:image/png;base64,") for s in sources)  # the worst frame
    links = set(re.findall(r'href="([^"#]+)"', page)) | set(re.findall(r'<video[^>]* src="([^"]+)"', page))
    assert {"metrics.csv", "summary.json", "video.mp4", "error.png", "angles.png"} <= links
    assert [link for link in links if not (out / link).is_file()] == []
    summary = json.loads(written["summary"].read_text())
    assert f"{summary['mean_iou']:.3f}" in page and "hierarchical-greedy (paper preset)" in page
    assert all(f"<code>{html.escape(e.name)}</code>" in page for e in glossary.METRICS_COLUMNS)


def test_an_interrupted_run_says_so_on_its_page(tmp_path):
    run = build(frames=3, renders_per_frame=60)
    result = run.track()
    result.interrupted = True
    page = write_report(result, run.model, tmp_path, video=False)["report"].read_text()
    assert "Interrupted: 3 of 3 frames" in page


def test_silenv_outputs_prints_the_tables_the_readme_shows(capsys):
    assert main(["outputs"]) == 0
    text = capsys.readouterr().out
    assert text == glossary.markdown()
    assert all(f"`{e.name}`" in text for e in glossary.SUMMARY_KEYS + glossary.METRICS_COLUMNS)
    assert text.strip() in README.read_text(), "README's output tables are stale: paste `silenv outputs` there"


def test_version_and_module_entry_point():
    out = subprocess.run([sys.executable, "-m", "silenv", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"silenv {silenv.__version__}"


def _help(command: str) -> str:
    sub = build_parser()._subparsers._group_actions[0].choices[command]  # type: ignore[union-attr]
    return re.sub(r"\s+", " ", sub.format_help())


def test_the_help_shows_the_defaults_the_code_uses_and_the_choices():
    track, render = _help("track"), _help("render")
    d = RunConfig()
    for flag in ("--resolution", "--scene", "--optimizer", "--error"):
        value = getattr(d, TRACK_FLAGS[flag].field)
        assert re.search(rf"{flag} \S+ .*?\(default: {re.escape(str(value))}\)", track), flag
    assert f"(default: {d.resolution})" in render and "160x120" not in render
    assert "--backend {auto,fast,mujoco,raycast}" in track and "{chamfer,iou,normalized,xor}" in track
    assert "hierarchical-greedy: chains, fast, paper" in track and "hand: abduction, flexion" in track
    assert track.count("(default:") >= len(TRACK_FLAGS)
    assert "(default: fast,mujoco,raycast)" in _help("bench")


def test_summary_json_is_strict_json_with_null_for_a_missing_figure(tmp_path):
    run = silenv.build(frames=2, resolution="40x30")
    written = write_report(run.track(), run.model, tmp_path, video=False, plot=False)

    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")

    summary = json.loads(written["summary"].read_text(), parse_constant=refuse)
    assert summary["recovered_losses"] == 0 and summary["mean_frames_to_reacquire"] is None
