"""A sweep stopped again and again (SIGINT, SIGTERM, SIGKILL; after k rows, with runs in flight, during the
report) loses no recorded run, repeats none, leaves no process behind, and ends with the table an
uninterrupted sweep writes.

Driven by events, not by time: the sweep runs ``silenv compare`` in a child process whose record writer
(or report) pauses at the chosen point and says so in a marker file; the test waits for the marker, then
signals. Every wait has a generous deadline that only a hang would reach.
"""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from silenv.experiments.sweep import read_results, run_sweep, sweep_from_dict

SWEEP = {"name": "faults", "base": {"frames": 3, "resolution": "40x30", "cameras": 1, "scene": "hand",
                                    "sequence": "flexion"},
         "grid": {"optimizer": ["hierarchical-greedy", "random-search", "pso"]}, "seeds": 2}
_TIMING = {"frames_per_second", "wall_seconds", "seconds"}
_DEADLINE_S = 240  # only a hang takes this long

_DRIVER = """
import sys, time
import silenv.cli.commands as commands
import silenv.experiments.sweep as sweep
from silenv.cli import main

append, count = sweep._append, [0]

def pause():
    open(sys.argv[3], "w").close()
    time.sleep(3600)  # until the test's signal

def pausing(path, row):
    append(path, row)
    count[0] += 1
    if sys.argv[1] == "rows" and count[0] == int(sys.argv[2]):
        pause()

if __name__ == "__main__":  # the workers are spawned: they import this file and must not run it
    mode, config, out = sys.argv[1], sys.argv[4], sys.argv[5]
    sweep._append = pausing
    if mode == "report":
        commands.plot_sweep = lambda *args, **kwargs: pause()
    sys.exit(main(["compare", config, "--out", out, "--workers", "2", "--quiet"]))
"""


def _table(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return [{k: v for k, v in row.items() if k not in _TIMING} for row in csv.DictReader(fh)]


def _children(pid: int) -> list[int]:
    """Every process whose parent is ``pid`` (the sweep's workers)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rpartition(")")[2].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def _wait_for(condition, what: str) -> None:
    deadline = time.monotonic() + _DEADLINE_S
    while not condition():
        assert time.monotonic() < deadline, f"gave up waiting for {what}"
        time.sleep(0.05)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The table of the sweep run without any interruption."""
    out = tmp_path_factory.mktemp("reference")
    return _table(run_sweep(sweep_from_dict(SWEEP), out, workers=1, progress=False))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads processes from /proc")
def test_a_sweep_stopped_many_times_loses_nothing_repeats_nothing_and_leaves_nothing(tmp_path, reference):
    config, out = tmp_path / "sweep.json", tmp_path / "out"
    config.write_text(json.dumps(SWEEP))
    driver = tmp_path / "driver.py"
    driver.write_text(_DRIVER)
    rng = np.random.default_rng(0)
    total = len(reference)
    stops = [(signal.SIGINT, "rows"), (signal.SIGKILL, "rows"), (signal.SIGTERM, "rows"), (signal.SIGINT, "report"),
             (signal.SIGKILL, "report")]
    expected_exit = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGKILL: -signal.SIGKILL}
    for sig, mode in stops:
        before = [r["run_id"] for r in read_results(out)] if out.exists() else []
        if mode == "rows" and len(before) >= total - 1:
            continue  # nothing left to stop in the middle of
        k = int(rng.integers(1, total - len(before))) if mode == "rows" else 0
        marker = tmp_path / f"paused-{sig.name}-{mode}"
        proc = subprocess.Popen([sys.executable, str(driver), mode, str(k), str(marker), str(config), str(out)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        _wait_for(lambda m=marker, p=proc: m.exists() or p.poll() is not None, f"the sweep to pause ({sig.name})")
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        workers = _children(proc.pid)
        proc.send_signal(sig)
        try:
            code = proc.wait(timeout=_DEADLINE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            pytest.fail(f"the sweep did not stop on {sig.name}")
        stderr = proc.stderr.read() if proc.stderr else ""
        assert code == expected_exit[sig], stderr
        assert "Traceback" not in stderr and "leaked" not in stderr, stderr
        _wait_for(lambda ws=workers: not any(Path(f"/proc/{w}").exists() for w in ws), "the workers to end")
        after = [r["run_id"] for r in read_results(out)]
        assert after[:len(before)] == before  # every run recorded before is kept, as it was
        assert len(after) == len(set(after))  # none twice
        if mode == "rows":
            assert len(after) >= len(before) + k  # what finished before the stop is recorded
    subprocess.run([sys.executable, "-m", "silenv", "compare", str(config), "--out", str(out), "--workers", "2",
                    "--quiet"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   timeout=_DEADLINE_S)
    final = [r["run_id"] for r in read_results(out)]
    assert len(final) == len(set(final)) == total
    assert sorted(_table(out / "results.csv"), key=str) == sorted(reference, key=str)
    assert not [p for p in os.listdir(tmp_path) if p.startswith("core")]
