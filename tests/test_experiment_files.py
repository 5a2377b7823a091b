"""The sweep files under experiments/ that the README's Results come from: each loads (every run's settings
valid, its recordings found) wherever the shared data is, and the comparison of issue 18's search methods
covers what the README reports: every method at 150, 600 and 1,600 renders per frame on the real and the
synthetic motions."""

from pathlib import Path

import pytest

from silenv.core.data import data_root
from silenv.core.exceptions import InputError
from silenv.experiments.sweep import load_sweep

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"
SWEEPS = sorted(EXPERIMENTS.glob("*.yaml"))
METHODS = {("hierarchical-greedy", "paper"), ("hierarchical-greedy", "spend"), ("cma-es", None), ("pso", None),
           ("pso", "forth"), ("pso", "forth-hierarchical"), ("nevergrad:NGOpt", None), ("annealed-pf", None),
           ("annealed-pf", "partitioned"), ("staged-search", None)}


def _needs_data(path: Path) -> bool:
    return "$SILENV_DATA" in path.read_text()


@pytest.mark.parametrize("path", SWEEPS, ids=[p.stem for p in SWEEPS])
def test_each_sweep_file_loads(path):
    if _needs_data(path) and data_root() is None:
        pytest.skip("the shared data (SILENV_DATA or ../shared/data) is not here")
    try:
        sweep = load_sweep(path)
    except InputError as exc:
        missing = "holds no trained policy" in str(exc) or "holds no proposal network" in str(exc)
        if not missing or "/runs/" not in str(exc):  # only what a header trains into runs/ may be missing
            raise
        pytest.skip(f"needs the policy or network its header trains first: {exc}")
    assert sweep.runs and len({r.run_id for r in sweep.runs}) == len(sweep.runs)


@pytest.mark.parametrize("scene, motions", [("body", 3), ("hand", 3)])
def test_the_search_method_sweeps_cover_every_method_and_budget(scene, motions):
    if data_root() is None:
        pytest.skip("the shared data (SILENV_DATA or ../shared/data) is not here")
    sweep = load_sweep(EXPERIMENTS / f"compare_search_methods_{scene}.yaml")
    configs = [r.config for r in sweep.runs]
    assert {(c.optimizer, c.preset) for c in configs} == METHODS
    assert {150, 600, 1600} <= {c.renders_per_frame for c in configs}
    assert len({(str(c.sequence), str(c.cameras)) for c in configs}) == motions
    assert {c.scene for c in configs} == {scene}
    sequences = " ".join(str(c.sequence) for c in configs)
    assert ("bvh:" in sequences) if scene == "body" else ("leap:" in sequences and "random" in sequences)
