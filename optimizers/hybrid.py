"""A staged search: predictions, then a list of stages (smoothed-gradient descent, partitioned random search,
pair moves, batched greedy polish), each with its share of the frame's budget.

``stages`` is a list of ``[kind, share, options]``: ``kind`` one of

- ``"descent"``: :func:`~.local.smoothed_descent` over every DOF (options ``scale``, ``samples``, ``line``,
  ``min_scale``, ``restart``);
- ``"blocks"``: partitioned random search (:func:`block_rounds`): the DOF groups (``groups``, else the problem's chains)
  one at a time, root first, ``batch`` candidates each (None: what visits every group once in the stage's
  share, 16 to 64), ``spread`` steps shrinking by ``shrink`` over
  ``rounds`` rounds, elitist; ``global_share`` of each batch moves every DOF by ``global_spread`` steps;
  ``layers``, ``elite``, ``layer_shrink``, ``broad``, ``broad_spread`` make it a beam search (see
  :func:`block_rounds`); ``skip_root`` leaves out the first group, ``skip_leaves`` the groups inside the
  leaf chains (for a ``"limbs"`` stage to search);
- ``"limbs"``: partitioned search of the leaf chains at once (:func:`limb_rounds`): ``batch`` candidates each
  moving every leaf chain (the fingers; head, arms and legs), each chain's move taken from the candidate whose
  own pixels score best (errors by chain, :class:`~silenv.optimizers.base.ByChain`), the moves combined into
  one pose; ``spread`` steps, shrunk by ``shrink`` every ``len(leaves)`` rounds. Where the driver gives no
  errors by chain it is a random search of the leaf chains together;
- ``"pairs"``: coupled moves of a root DOF with a DOF of the next level (both signs), at ``scales``;
- ``"polish"``: :func:`~.local.pattern_search`;

``share`` is the share of the frame's budget the stage may spend (what a stage leaves unspent goes to the
next). Before the stages the pose carried in and its constant-velocity prediction (``velocity`` times the
last frame's motion) are evaluated, and with ``hypotheses`` > 1 the best distinct poses of the last frame
(multi-hypothesis tracking: ``hypotheses`` kept, at least ``distinct`` steps apart in rms) are re-evaluated,
the stages start from the best of them, and each other one is refined by CMA-ES with its part of a
``hypothesis_share`` of the budget. ``anchor`` ranks poses inside the search by their error plus ``anchor``
pixels per DOF step moved from the frame's start pose (a tie-break that stops DOFs the silhouettes cannot
see from wandering; the pose recorded for the frame is still the one of least error). The search is stateless
within the object except for that
memory of the last frames, which ``setup`` forgets.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
from silenv.optimizers.base import (
    ByChain,
    OptionError,
    Problem,
    Search,
    SequentialOptimizer,
    check_positive,
    check_whole,
)
from silenv.optimizers.local import CmaState, MotionMemory, cma_search, dof_groups, pattern_search, smoothed_descent
from silenv.optimizers.registry import register

from silenv.core.checks import is_finite_number

__all__ = ["StagedSearch", "block_rounds", "limb_rounds", "pair_moves"]

_STAGE_KINDS = ("descent", "blocks", "limbs", "pairs", "polish", "cma")
_STAGE_OPTIONS: dict[str, dict[str, Any]] = {
    "descent": {"scale": 2.0, "samples": 32, "line": [0.5, 1.0, 2.0, 4.0], "min_scale": 0.25, "restart": True},
    "blocks": {"batch": None, "rounds": 3, "spread": 4.0, "shrink": 0.5, "global_share": 0.25, "global_spread": 1.0,
               "layers": 1, "elite": 8, "layer_shrink": 0.6, "broad": 0.0, "broad_spread": 12.0, "skip_root": False,
               "skip_leaves": False},
    "limbs": {"batch": 32, "spread": 2.0, "shrink": 0.5},
    "pairs": {"scales": [4.0, 2.0, 1.0]},
    "polish": {"scale": 1.0, "min_scale": 0.25},
    "cma": {"popsize": 32, "sigma": 1.5, "forget": 0.2, "min_sigma": 0.05},
}
# measured best on real motion (issue 18): a partitioned beam search of each limb, then CMA-ES over every DOF
# (64 candidates a batch: at 4000 renders on the body the share covers six of its seven chains, the last, the
# right leg, left to CMA-ES; sized to visit all seven, 57 a batch, it measured 44 mm against 20 on CMU 13_26)
DEFAULT_STAGES = [["blocks", 0.3, {"layers": 3, "rounds": 1, "broad": 0.5, "batch": 64}],
                  ["cma", 0.6, {"sigma": 1.0, "forget": 0.0}], ["polish", 0.1, {}]]


def _distinct_best(X: np.ndarray, f: np.ndarray, k: int, scale: np.ndarray, distance: float) -> np.ndarray:
    """Rows of the ``k`` best candidates, each at least ``distance`` (rms, in units of ``scale``) from those chosen
    before it (best first); filled up with the next best when too few are distinct."""
    order = np.argsort(f, kind="stable")
    Z = X[order] / scale
    d2 = ((Z[:, None, :] - Z[None, :, :]) ** 2).mean(axis=2)  # (m, m) squared rms distances, best first
    chosen: list[int] = []
    limit = distance * distance
    for i in range(len(order)):
        if not chosen or d2[i, chosen].min() >= limit:
            chosen.append(i)
            if len(chosen) == k:
                break
    if len(chosen) < k:
        chosen += [i for i in range(len(order)) if i not in chosen][: k - len(chosen)]
    return order[np.array(chosen)]


def block_rounds(problem: Problem, groups: list[np.ndarray], best: Any, renders: int, rng: np.random.Generator,
                 batch: int = 64, rounds: int = 3, spread: float = 4.0, shrink: float = 0.5,
                 global_share: float = 0.25, global_spread: float = 1.0, layers: int = 1, elite: int = 8,
                 layer_shrink: float = 0.6, broad: float = 0.0, broad_spread: float = 12.0) -> Search:
    """Partitioned random search around ``best()`` (the best pose so far, read at each group's first batch).

    Each visit of a group runs ``layers`` batches: the first around the best pose (a share ``broad`` of it
    drawn far wider, ``broad_spread`` steps, for a mode the local draws cannot reach), each later one around
    the ``elite`` best distinct candidates of the visit so far (a beam: a second mode of the group survives
    a layer), its spread shrunk by ``layer_shrink``.
    """
    n_global = int(round(batch * global_share))
    used, rnd = 0, 0
    while used + batch <= renders:
        for group in groups:
            if used + batch > renders:
                return
            parents = best()[None]
            pool_x: np.ndarray | None = None
            pool_f: np.ndarray | None = None
            sd_group = spread
            for layer in range(max(1, layers)):
                if used + batch > renders:
                    return
                sd = np.zeros(problem.n_dof)
                sd[group] = sd_group * problem.steps[group]
                noise = rng.normal(0.0, 1.0, (batch, problem.n_dof)) * sd
                if layer == 0:
                    n_broad = int(round(batch * broad)) if rnd == 0 else 0
                    if n_broad:
                        noise[batch - n_broad:, group] *= broad_spread / sd_group
                    if n_global:
                        jitter = rng.normal(0.0, 1.0, (n_global, problem.n_dof))
                        noise[:n_global] += jitter * (global_spread * problem.steps)
                X = problem.clip(parents[np.arange(batch) % len(parents)] + noise)
                f = np.asarray((yield X), dtype=np.float64)
                used += batch
                pool_x = X if pool_x is None else np.concatenate([pool_x, X])
                pool_f = f if pool_f is None else np.concatenate([pool_f, f])
                keep = _distinct_best(pool_x[:, group], pool_f, elite, problem.steps[group], sd_group)
                pool_x, pool_f = pool_x[keep], pool_f[keep]
                parents = pool_x
                sd_group *= layer_shrink
        rnd += 1
        if rnd < rounds:
            spread *= shrink


def limb_rounds(problem: Problem, best: Any, renders: int, rng: np.random.Generator, batch: int = 32,
                spread: float = 2.0, shrink: float = 0.5, cost: Any = None) -> Search:
    """Search the leaf chains of ``problem`` at once around ``best()``, each scored by its own pixels.

    Each round draws ``batch - 1`` candidates that move every leaf chain by Gaussian steps (``spread`` DOF steps,
    shrunk by ``shrink`` every ``len(leaves)`` rounds, the schedule per render of visiting the leaves one by one)
    and keeps ``best()`` itself as row 0, yielded as :class:`ByChain`; each leaf chain then takes its DOFs from
    the candidate of least error in that chain's column (plus ``cost(X, dofs)``, a per-candidate penalty, if
    given), and the combined pose is yielded once more. A chain's column counts the model pixels outside the
    target that it covers (unless an earlier chain does) and the uncovered target pixels nearest to it, so
    where the limbs do not overlap in the images each chain's choice is that of a search of it alone. Without
    errors by chain (a driver that gives none) the best candidate is all that is kept.
    """
    leaves = problem.leaf_chains
    dofs = np.concatenate([problem.chains[c] for c in leaves])
    sd = np.zeros(problem.n_dof)
    used, rnd = 0, 0
    while used + batch + 1 <= renders:
        x = best()
        sd[dofs] = spread * problem.steps[dofs]
        X = np.repeat(x[None], batch, axis=0)
        X[1:] += rng.normal(0.0, 1.0, (batch - 1, problem.n_dof)) * sd
        X = problem.clip(X)
        f, E = yield ByChain(X)
        used += batch
        if E is not None:
            combined = x.copy()
            for c in leaves:
                own = problem.chains[c]
                score = E[:, c] + (cost(X, own) if cost is not None else 0.0)
                combined[own] = X[int(np.argmin(score)), own]
            if not (X == combined).all(axis=1).any():
                yield combined[None]
                used += 1
        rnd += 1
        if rnd % len(leaves) == 0:
            spread *= shrink


def pair_moves(problem: Problem, x: np.ndarray, scale: float) -> np.ndarray:
    """Coupled moves of a root DOF and a DOF of the next level, all four sign combinations: ``x + s (+-e_i +-e_j)``
    in steps: a parent turning while its child turns back, a valley no one-DOF move crosses."""
    roots = problem.levels[0]
    children = problem.levels[1] if len(problem.levels) > 1 else roots
    i, j = (a.ravel() for a in np.meshgrid(roots, children, indexing="ij"))
    m = i.size
    batch = np.repeat(x[None], 4 * m, axis=0)
    r = np.arange(m)
    for q, (si, sj) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        batch[q * m + r, i] += si * scale * problem.steps[i]
        batch[q * m + r, j] += sj * scale * problem.steps[j]
    return problem.clip(batch)


@register("staged-search")
class StagedSearch(SequentialOptimizer):
    """Predictions, then stages of smoothed descent, partitioned random search, pair moves and greedy polish."""

    defaults = {"stages": DEFAULT_STAGES, "groups": None, "velocity": 0.8, "hypotheses": 1, "distinct": 2.0,
                "anchor": 0.1, "anchor_prediction": False, "own_track": False, "hypothesis_share": 0.25}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        o = self.options
        check_whole(self.name, o, ["hypotheses"])
        check_positive(self.name, o, ["distinct"])
        if not is_finite_number(o["anchor"]) or o["anchor"] < 0:
            raise OptionError(f"{self.name}: option 'anchor' must be a number of at least 0, got {o['anchor']!r}")
        v = o["velocity"]
        if not is_finite_number(v) or not 0 <= v <= 1.5:
            raise OptionError(f"{self.name}: option 'velocity' must be a number in [0, 1.5], got {o['velocity']!r}")
        if o["groups"] is not None and not isinstance(o["groups"], (list, tuple)):
            raise OptionError(f"{self.name}: groups is a list of lists of DOF names, got {o['groups']!r}")
        self._stages = self._check_stages(o["stages"])
        self._motion = MotionMemory()
        self._asked = 0
        self._memory: list[tuple[np.ndarray, float]] = []  # (pose, error) of the frame, for the hypotheses
        self._hypotheses: np.ndarray | None = None
        self._lead_x: np.ndarray = np.zeros(0)  # the best pose of the frame by the anchored error, and that error
        self._lead_f = np.inf

    def _check_stages(self, stages: Any) -> list[tuple[str, float, dict[str, Any]]]:
        if not isinstance(stages, (list, tuple)) or not stages:
            raise OptionError(f"{self.name}: stages is a non-empty list of [kind, share, options], got {stages!r}")
        out = []
        for stage in stages:
            if not isinstance(stage, (list, tuple)) or len(stage) not in (2, 3) or stage[0] not in _STAGE_KINDS:
                raise OptionError(f"{self.name}: a stage is [kind, share, options] with kind one of {_STAGE_KINDS}, "
                                  f"got {stage!r}")
            kind, share = stage[0], stage[1]
            extra = dict(stage[2]) if len(stage) == 3 else {}
            if not is_finite_number(share) or not 0 < share <= 1:
                raise OptionError(f"{self.name}: a stage's share of the budget is in (0, 1], got {share!r}")
            unknown = sorted(set(extra) - set(_STAGE_OPTIONS[kind]))
            if unknown:
                raise OptionError(f"{self.name}: unknown option(s) {unknown} of stage {kind!r}; options: "
                                  f"{sorted(_STAGE_OPTIONS[kind])}")
            merged = {**_STAGE_OPTIONS[kind], **extra}
            if kind == "limbs":
                check_whole(f"{self.name} stage 'limbs'", merged, ["batch"], least=2)
                check_positive(f"{self.name} stage 'limbs'", merged, ["spread", "shrink"])
            out.append((kind, float(share), merged))
        return out

    def min_renders_per_frame(self, problem: Problem) -> int:
        return 2 * problem.n_dof

    def min_renders_reason(self, problem: Problem) -> str:
        return f"one step up and one down for each of the {problem.n_dof} DOFs"

    def setup(self, problem: Problem, renders_per_frame: int | None = None) -> None:
        super().setup(problem, renders_per_frame)
        self._groups = dof_groups(problem, self.options["groups"], self.name)
        self._motion.reset()
        self._hypotheses = None
        self._memory = []
        self._cma: dict[int, CmaState] = {}
        self._previous_lead: np.ndarray | None = None

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        self._asked += len(X)
        if int(self.options["hypotheses"]) > 1:
            self._remember(X, f)
        g = self._anchored(X, f)
        i = int(g.argmin())
        if g[i] < self._lead_f:
            self._lead_x, self._lead_f = X[i].copy(), float(g[i])
        self._previous_lead = self._lead_x
        super()._tell(X, g)

    def _anchored(self, X: np.ndarray, f: np.ndarray) -> np.ndarray:
        """The errors the stages rank by: ``f + anchor * sum |x - x0| / steps`` (pixels per step moved from the
        frame's start pose), so that among poses the silhouettes cannot tell apart (a straight arm's twist, a
        hidden phalanx) the search stays where the last frame left it instead of wandering."""
        return f + self._anchor_cost(X)

    def _anchor_cost(self, X: np.ndarray, dofs: np.ndarray | slice = slice(None)) -> np.ndarray | float:
        """The anchor's term of :meth:`_anchored` over ``dofs`` (all by default; one chain's, for ranking that
        chain's moves in a ``limbs`` stage)."""
        w = float(self.options["anchor"])
        if not w:
            return 0.0
        return w * (np.abs(X[:, dofs] - self._anchor[dofs]) / self.problem.steps[dofs]).sum(axis=1)

    # --- hypotheses carried between frames ----------------------------------------------------------------
    def _remember(self, X: np.ndarray, f: np.ndarray) -> None:
        """Keep the best distinct poses of the frame (greedy: best first, each ``distinct`` rms steps from those
        kept)."""
        k = int(self.options["hypotheses"])
        take = np.argsort(f)[: 4 * k]
        pool = self._memory + [(X[i], float(f[i])) for i in take]
        pool.sort(key=lambda e: e[1])
        kept: list[tuple[np.ndarray, float]] = []
        steps, distinct = self.problem.steps, float(self.options["distinct"])
        for pose, err in pool:
            if all(np.sqrt((((pose - q) / steps) ** 2).mean()) >= distinct for q, _ in kept):
                kept.append((pose, err))
                if len(kept) == k:
                    break
        self._memory = kept

    # --- the search ---------------------------------------------------------------------------------------
    def _search(self, x0: np.ndarray, f0: float) -> Search:
        o, p, rng = self.options, self.problem, self.rng
        own = self._previous_lead if (o["own_track"] and self._previous_lead is not None) else None
        self._motion.push(x0 if own is None else own)
        self._anchor = (x0 if own is None else own).copy()
        self._lead_x, self._lead_f = x0.copy(), float(f0) + (self._anchored(x0[None], np.array([0.0]))[0]
                                                              if own is not None else 0.0)
        carried = [pose for pose, _ in self._memory[1:]] if int(o["hypotheses"]) > 1 else []
        self._memory = []
        renders = self.renders_per_frame if self.renders_per_frame is not None else 5000
        start = self._asked
        first: list[np.ndarray] = []
        v = self._motion.velocity()
        if v is not None and o["velocity"] > 0 and np.any(v):
            first.append(x0 + o["velocity"] * v)
        first += carried
        if own is not None:
            first.insert(0, own)
        if first:
            yield p.clip(np.array(first))
            if o["anchor_prediction"]:  # the anchor follows the better of the start pose and the predictions
                self._anchor = self._lead_x.copy()
        alternatives = [pose for pose in carried]
        main_renders = renders
        if alternatives:
            main_renders = int(renders * (1.0 - float(o["hypothesis_share"])))
        planned = 0.0
        for kind, share, so in self._stages:
            planned += share
            left = int(main_renders * min(planned, 1.0)) - (self._asked - start)
            if left <= 0:
                continue
            x, fx = self._lead_x.copy(), self._lead_f
            if kind == "descent":
                yield from smoothed_descent(p, x, fx, left, rng, int(so["samples"]), float(so["scale"]),
                                            float(so["min_scale"]), 0.5, tuple(so["line"]), restart=bool(so["restart"]))
            elif kind == "blocks":
                # a batch size that visits every group once within the stage's share (16 to 64), unless given
                groups = self._groups[1:] if so["skip_root"] and len(self._groups) > 1 else self._groups
                if so["skip_leaves"]:  # the groups inside the leaf chains are left to a "limbs" stage
                    leaf = np.zeros(p.n_dof, dtype=bool)
                    leaf[np.concatenate([p.chains[c] for c in p.leaf_chains])] = True
                    groups = [g for g in groups if not leaf[g].all()] or groups
                batch = so["batch"] or int(np.clip(left // (len(groups) * max(1, int(so["layers"]))), 16, 64))
                yield from block_rounds(p, groups, lambda: self._lead_x, left, rng, int(batch),
                                        int(so["rounds"]), float(so["spread"]), float(so["shrink"]),
                                        float(so["global_share"]), float(so["global_spread"]), int(so["layers"]),
                                        int(so["elite"]), float(so["layer_shrink"]), float(so["broad"]),
                                        float(so["broad_spread"]))
            elif kind == "limbs":
                yield from limb_rounds(p, lambda: self._lead_x, left, rng, int(so["batch"]), float(so["spread"]),
                                       float(so["shrink"]), self._anchor_cost)
            elif kind == "pairs":
                for scale in so["scales"]:
                    batch = pair_moves(p, self._lead_x, float(scale))
                    if (self._asked - start) + len(batch) > int(main_renders * min(planned, 1.0)):
                        break
                    yield batch
            elif kind == "cma":
                key = int(so["popsize"])
                state = self._cma.get(key)
                if state is None:
                    state = self._cma[key] = CmaState(p.n_dof, key, float(so["sigma"]))
                else:
                    state.forget(float(so["forget"]))
                yield from cma_search(p, x, left, rng, state, float(so["min_sigma"]))
            else:
                yield from pattern_search(p, x, fx, left, float(so["scale"]), float(so["min_scale"]))
        # multi-hypothesis tracking: each pose carried from the last frame (distinct from the main track) is
        # refined with a share of the budget by CMA-ES with the main search's covariance, so a mode that an
        # ambiguous frame made second-best is still followed and can take over when it becomes the best
        for k, pose in enumerate(alternatives):
            left = int(main_renders + (renders - main_renders) * (k + 1) / len(alternatives)) - (self._asked - start)
            if left <= 0:
                continue
            main = next(iter(self._cma.values()), None)
            state = copy.deepcopy(main) if main is not None else CmaState(p.n_dof, 32, 1.0)
            state.reset_paths()
            yield from cma_search(p, p.clip(pose), left, rng, state)


def stages_option(stages: Sequence[Sequence[Any]]) -> list[list[Any]]:
    """``stages`` as plain lists (for a run's settings)."""
    return [list(s) for s in stages]
