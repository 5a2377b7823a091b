"""The two doors onto one frame loop, compared: an episode of ``env.step`` and a Tracker's run on its sequence."""

from collections.abc import Callable

import numpy as np


def assert_same_through_both_doors(env, policy: Callable, tracker, budget: int | None, seed: int = 4) -> None:
    """Play one episode of ``policy`` in ``env`` (reset with ``seed``), then ``tracker`` over the env's sequence
    from the same start: the same renders (at most ``budget``, unless None: hooks may grant more) and poses in every
    frame."""
    obs, info = env.reset(seed=seed)
    start = info["pose"].copy()
    truncated = False
    while not truncated:
        obs, _, _, truncated, info = env.step(policy(obs, info))
    through_env = env.session.records
    through_tracker = tracker.run(env.sequence, start=start).records
    assert len(through_env) == len(through_tracker) == env.sequence.n_frames
    for a, b in zip(through_env, through_tracker, strict=True):
        assert a.renders == b.renders and (budget is None or a.renders <= budget)
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-9)
