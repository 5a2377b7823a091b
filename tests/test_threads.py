"""Thread settings and the render pool: values, errors, the cores shared out, and when a batch is shared out.

Nothing here is timed: these check what runs where, not how fast (``silenv bench`` measures that).
"""

import json
import os
import subprocess
import sys
import threading

import numpy as np
import pytest

import silenv
import silenv.core.threads as threads
import silenv.rendering.fast as fast
from silenv.core.exceptions import OptionError
from silenv.core.threads import ThreadPool, available_cores, check_threads, default_threads, share_cores
from silenv.experiments.sweep import run_sweep, sweep_from_dict
from silenv.tracking.build import build
from silenv.tracking.config import RunConfig


@pytest.fixture
def four_cores(monkeypatch):
    """A process allowed four cores, whatever this machine has."""
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    monkeypatch.delenv(threads.THREADS_ENV, raising=False)


def test_the_cores_are_the_process_affinity(monkeypatch):
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {3})
    assert available_cores() == 1


def test_thread_counts_are_checked(four_cores):
    assert check_threads(None) is None and check_threads(3) == 3 and check_threads(np.int64(4)) == 4
    for bad in (0, -1, 5):
        with pytest.raises(OptionError, match=r"threads must be from 1 to 4 \(the cores this process may use"):
            check_threads(bad)
    for bad in (1.5, True, "2", [2]):
        with pytest.raises(OptionError, match="threads must be a whole number of threads from 1 to 4"):
            check_threads(bad)


def test_the_default_is_every_core_or_silenv_threads(four_cores, monkeypatch):
    assert default_threads() == 4
    monkeypatch.setenv("SILENV_THREADS", "2")
    assert default_threads() == 2
    monkeypatch.setenv("SILENV_THREADS", "many")
    with pytest.raises(OptionError, match="SILENV_THREADS must be a whole number of threads, got 'many'"):
        default_threads()


def test_workers_share_the_cores_and_never_exceed_them(four_cores):
    assert [share_cores(w) for w in (1, 2, 3, 4, 8)] == [4, 2, 1, 1, 1]
    assert share_cores(2, 2) == 2
    with pytest.raises(OptionError, match=r"3 workers x 2 threads each is 6 threads for the 4 cores .*at most 1 with"):
        share_cores(3, 2)


def test_the_pool_covers_every_index_once_and_raises_a_workers_error():
    pool, seen, lock = ThreadPool(), [], threading.Lock()

    def work(first, last):
        with lock:
            seen.extend(range(first, last))

    pool.run(work, 103, threads=3, chunk=8)
    assert sorted(seen) == list(range(103)) and pool.helpers == 2

    def fail(first, last):
        if first >= 40:
            raise ValueError(f"chunk {first}")

    with pytest.raises(ValueError, match="chunk"):
        pool.run(fail, 100, threads=3, chunk=10)
    pool.run(work, 5, threads=3, chunk=8)  # one chunk: no helper is woken for it
    assert pool.helpers == 2


def test_small_batches_stay_on_the_calling_thread_and_large_ones_are_shared(four_cores, monkeypatch):
    pool = ThreadPool()
    monkeypatch.setattr(fast, "_POOL", pool)
    scene = silenv.load_scene("hand", cameras=2)
    renderer = silenv.make_renderer(scene, "fast", (40, 30), threads=2)
    serial = silenv.make_renderer(scene, "fast", (40, 30), threads=1)
    poses = scene.pose_space.sample(np.random.default_rng(0), 32)
    assert renderer.threads == 2 and renderer.parallel_units == fast.PARALLEL_UNITS
    renderer.render(poses[:2])  # 4 (pose, camera) images: under the threshold
    assert pool.helpers == 0
    shared = renderer.render(poses)  # 64 images: shared out
    assert pool.helpers == 1
    np.testing.assert_array_equal(shared, serial.render(poses))


def test_run_settings_carry_threads_to_the_renderer_and_refuse_what_cannot_work(four_cores):
    run = build(RunConfig(threads=1, frames=2))
    assert run.model.threads == 1 and run.track().summary()["threads"] == 1
    assert build(RunConfig(frames=2)).model.threads == 4  # every core of the process
    with pytest.raises(OptionError, match="run setting 'threads' must be from 1 to 4"):
        RunConfig(threads=0)
    with pytest.raises(OptionError, match="run setting 'threads' must be left unset when backend_options gives"):
        RunConfig(threads=1, backend_options={"threads": 1})
    with pytest.raises(OptionError, match="backend 'mujoco' has none"):
        build(RunConfig(threads=1, backend="mujoco", frames=2))


def test_a_sweep_gives_each_worker_its_share_of_the_cores(tmp_path):
    sweep = sweep_from_dict({"name": "share", "base": {"frames": 2, "resolution": "40x30", "cameras": 1},
                             "grid": {"optimizer": ["hierarchical-greedy", "random-search"]}})
    run_sweep(sweep, tmp_path / "pool", workers=2, progress=False)
    ran = [json.loads(p.read_text())["threads"] for p in (tmp_path / "pool" / "runs").glob("*/summary.json")]
    assert ran == [share_cores(2)] * 2  # 2 workers x their threads <= the cores
    too_many = sweep_from_dict({"name": "many", "base": {"frames": 2, "threads": 2}, "seeds": 2,
                                "grid": {"speed": [1.0, 2.0]}})
    if available_cores() < 4:
        with pytest.raises(OptionError, match="2 workers .--workers. x 2 threads each"):
            run_sweep(too_many, tmp_path / "many", workers=2, progress=False)


@pytest.mark.parametrize("given, expected", [(None, "PASSIVE"), ("ACTIVE", "ACTIVE")])
def test_the_learning_layer_makes_openmp_threads_wait_without_spinning_unless_told(given, expected):
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if given:
        env["OMP_WAIT_POLICY"] = given
    code = ("import os, sys, silenv.learning; assert 'torch' not in sys.modules; import torch; "
            "print(os.environ['OMP_WAIT_POLICY'])")  # set before PyTorch loads: OpenMP reads it once, then
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == expected
