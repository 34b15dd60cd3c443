"""The search over the gains: a seeded optuna study, its candidates gated by the loops' margins.

:func:`search` asks a seeded TPE sampler (optuna's, multivariate) for λ1, λ2, λ3 and ρ1, each log-uniform within
a factor ``box`` of the starting point (λ3's upper end cut at the largest λ3 the rate loops keep their margin
at, :func:`lambda3_edge`), and for each candidate:

1. the gate (:func:`autopilot.tune.margins.check_margins`): a candidate that is unstable, or short of a gain
   margin of 2 in any loop at the delay range, is **pruned** without a simulation (optuna's PRUNED: the sampler
   learns from it, the budget does not pay for it);
2. its campaign (``evaluate(gains, number) -> rows``, e.g. :class:`autopilot.tune.evaluate.CampaignEvaluator`);
3. its cost (:func:`autopilot.tune.cost.robust_cost`): a candidate with a diverged case is **rejected**
   (PRUNED too); else the cost is told to the study.

The starting point is enqueued first, so it is the first candidate evaluated and the result (the lowest cost
among the evaluated candidates) is never worse than it on its own campaign. ``budget`` counts the campaigns run
(the start included); at most ``max_asks`` (default 20 × budget) candidates are drawn in all, so a box the gate
prunes entirely ends. The same start, budget, seed and campaign give the same result: the sampler is seeded,
trials run one after the other, and a campaign's rows do not depend on where its cases ran.

The PID baseline is searched the same way over its own four loop gains, with its own gate and box
(:mod:`autopilot.tune.pid_gains`, passed as ``gate`` and ``bounds``).

optuna is the ``tune`` extra: it is imported only by :func:`search` (``MissingExtra`` without it).
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Callable

from autopilot.core.schedule import MIN_GAIN_MARGIN
from autopilot.tune.context import LoopContext
from autopilot.tune.cost import Cost, CostWeights, robust_cost
from autopilot.tune.gains import PARAMS, Gains
from autopilot.tune.margins import check_margins

__all__ = ["MissingExtra", "TrialRecord", "TuneResult", "search", "import_optuna", "lambda3_edge", "search_box",
           "INSTALL_HINT"]

INSTALL_HINT = "pip install -e '.[tune]'"


class MissingExtra(RuntimeError):
    """optuna (the ``tune`` extra) is not installed."""


def import_optuna():
    """optuna, or :class:`MissingExtra` naming the install command."""
    try:
        import optuna
    except ImportError:
        raise MissingExtra(f"autopilot tune needs optuna (the 'tune' extra): {INSTALL_HINT}") from None
    return optuna


@dataclass
class TrialRecord:
    """One candidate.

    Attributes
    ----------
    number : its place in the search (0: the start).
    gains : the candidate.
    state : ``complete`` (evaluated, its cost told), ``pruned`` (the gate: not simulated), ``rejected`` (a case
        diverged).
    cost : the cost and its terms (None when pruned).
    reason : why it was pruned or rejected.
    wall_s : the candidate's wall time (s).
    rows : its campaign's rows (empty when pruned).
    """

    number: int
    gains: Gains
    state: str
    cost: Cost | None = None
    reason: str = ""
    wall_s: float = 0.0
    rows: list = field(default_factory=list, repr=False)

    @property
    def value(self) -> float:
        return self.cost.value if (self.cost is not None and self.state == "complete") else math.inf

    def as_dict(self) -> dict:
        return {"number": self.number, "state": self.state, **self.gains.as_dict(),
                **(self.cost.as_dict() if self.cost is not None else {"cost_m": None}), "reason": self.reason,
                "wall_s": self.wall_s}


@dataclass
class TuneResult:
    """What :func:`search` found: ``best`` (None if every candidate was pruned or rejected), the ``start``, and
    every candidate in order (``trials``)."""

    best: TrialRecord | None
    start: TrialRecord
    trials: list[TrialRecord]
    seed: int
    budget: int
    box: dict

    @property
    def evaluated(self) -> int:
        return sum(1 for t in self.trials if t.state != "pruned")

    def at_box_edge(self, tol: float = 1.02) -> list[str]:
        """The best's gains within ``tol`` of an end of the search box (``"lambda1 high"``…): the best may lie
        beyond it, and a further search from it (``--start``) can go on."""
        if self.best is None:
            return []
        out = []
        for p, (lo, hi) in self.box.items():
            v = getattr(self.best.gains, p)
            if v >= hi / tol:
                out.append(f"{p} high")
            elif v <= lo * tol:
                out.append(f"{p} low")
        return out


def lambda3_edge(ctx: LoopContext, g: Gains, margin: float = MIN_GAIN_MARGIN, hi_factor: float = 100.0,
                 iters: int = 30) -> float:
    """The largest λ3 at which the rate loops (which depend on λ3 alone) keep ``margin`` at the delay range, with
    ``g``'s other gains; ``g.lambda3 · hi_factor`` if even that does, 0 if no λ3 down to 1e-6 of ``g``'s does."""
    rate = tuple(loop for loop in ("rate p", "rate q", "rate r") if loop in ctx.base.closed_loops())
    if not rate:
        return g.lambda3 * hi_factor

    def ok(lam3: float) -> bool:
        return check_margins(ctx, g.replace(lambda3=lam3), margin, loops=rate).ok

    hi = g.lambda3 * hi_factor
    if ok(hi):
        return hi
    lo = g.lambda3
    while not ok(lo):
        lo *= 0.5
        if lo < g.lambda3 * 1e-6:
            return 0.0
    for _ in range(iters):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def search_box(ctx: LoopContext, start: Gains, box: float, margin: float = MIN_GAIN_MARGIN) -> dict:
    """Each searched gain's ``(low, high)``: ``start / box`` to ``start · box``, λ3's high end at most
    :func:`lambda3_edge` (and never below the start's own λ3)."""
    if not box > 1.0:
        raise ValueError(f"box must be > 1 (got {box})")
    out = {p: (getattr(start, p) / box, getattr(start, p) * box) for p in PARAMS}
    edge = lambda3_edge(ctx, start, margin)
    lo, hi = out["lambda3"]
    out["lambda3"] = (lo, max(start.lambda3, min(hi, edge)))
    return out


def search(evaluate: Callable[[Gains, int], list[dict]], ctx: LoopContext, start: Gains, budget: int,
           seed: int = 0, weights: CostWeights = CostWeights(), capacity_N: float | None = None, box: float = 4.0,
           margin: float = MIN_GAIN_MARGIN, progress: Callable[[TrialRecord, "TrialRecord | None", int], None] | None = None,
           max_asks: int | None = None, gate: Callable | None = None, bounds: dict | None = None) -> TuneResult:
    """Search the gains (module docstring).

    Parameters
    ----------
    evaluate : ``evaluate(gains, number)`` → the candidate's campaign rows.
    ctx : the loops the gate judges candidates in.
    start : the first candidate (the first design, a file's gains or the scenario's); if it is short of the
        margin, the caller should bring it inside first (:func:`autopilot.tune.design.inside_margin`).
    budget : campaigns to run (≥ 1, the start included).
    seed : the sampler's seed.
    capacity_N : the thrusters' summed capacity for the cost's energy term (None: no energy term).
    box : the search range's factor about the start.
    progress : called after each candidate as ``progress(record, best_so_far, evaluated)``.
    max_asks : the most candidates drawn (default 20 × budget).
    gate, bounds : another family's gate ``gate(gains) -> MarginCheck`` and search box (the PID's:
        :mod:`autopilot.tune.pid_gains`); default the NN laws' (:func:`check_margins`, :func:`search_box`). The
        searched names are ``start.PARAMS``.
    """
    if budget < 1:
        raise ValueError(f"budget must be >= 1 (got {budget})")
    optuna = import_optuna()
    from optuna.distributions import FloatDistribution
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if bounds is None:
        bounds = search_box(ctx, start, box, margin)
    if gate is None:
        def gate(g):
            return check_margins(ctx, g, margin)
    dists = {p: FloatDistribution(lo, hi, log=True) for p, (lo, hi) in bounds.items()}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # multivariate TPE is marked experimental
        sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True,
                                             n_startup_trials=max(1, min(10, budget // 3)))
        study = optuna.create_study(direction="minimize", sampler=sampler)
        study.enqueue_trial(start.as_dict())
    trials: list[TrialRecord] = []
    best: TrialRecord | None = None
    evaluated = 0
    asks = max_asks if max_asks is not None else 20 * budget
    while evaluated < budget and len(trials) < asks:
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            trial = study.ask(dists)
        # flown (and written) to 4 significant digits; the sampler keeps its own values
        g = start.from_values(trial.params).rounded(4)
        if trial.number == 0:
            g = start  # the start exactly as given
        check = gate(g)
        if not check.ok:
            study.tell(trial, state=TrialState.PRUNED)
            rec = TrialRecord(trial.number, g, "pruned", reason=check.reason, wall_s=time.perf_counter() - t0)
        else:
            rows = evaluate(g, trial.number)
            evaluated += 1
            cost = robust_cost(rows, weights, capacity_N)
            if cost.rejected:
                study.tell(trial, state=TrialState.PRUNED)
                rec = TrialRecord(trial.number, g, "rejected", cost, cost.rejected, time.perf_counter() - t0, rows)
            else:
                study.tell(trial, cost.value)
                rec = TrialRecord(trial.number, g, "complete", cost, "", time.perf_counter() - t0, rows)
                if best is None or rec.value < best.value:
                    best = rec
        trials.append(rec)
        if progress is not None:
            progress(rec, best, evaluated)
    return TuneResult(best=best, start=trials[0], trials=trials, seed=seed, budget=budget, box=bounds)
