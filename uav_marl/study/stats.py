"""Statistics of a study, on rliable: IQM and mean with stratified-bootstrap intervals,
probability of improvement, sample-efficiency curves, performance profiles, time-to-target.

Scores are arrays of shape (runs, tasks) (a run is a seed; a task an evaluation scenario or a
wind level), curves (runs, tasks, points). Every interval is a 95% percentile interval from
rliable's stratified bootstrap with a fixed random state, so a report is reproducible.
"""

from __future__ import annotations

import functools
import inspect
import warnings
from collections.abc import Callable, Mapping

import numpy as np
from rliable import library as rly
from rliable import metrics

REPS = 2000
"""Bootstrap replications (rliable's default is 50,000; 2,000 keeps a report to seconds); the
functions here read it when called, where their `reps` is not given."""
SEED = 0


def _state() -> np.random.RandomState:
    return np.random.RandomState(SEED)


def _reproducible(func: Callable) -> Callable:
    """Run an rliable call on a fixed seed, quietly.

    rliable's stratified bootstrap draws its indices from numpy's global generator whatever
    random_state it is given, so the global state is seeded for the call (and restored after);
    and rliable hands arch a `random_state`, which arch 7 deprecates with a FutureWarning.
    Degenerate resamples (one seed) warn about nan; the report's verdicts need 3 seeds anyway.
    A `reps` not given is `REPS` at the call.
    """
    signature = inspect.signature(func)

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        call = signature.bind(*args, **kwargs)
        if call.arguments.get("reps") is None:  # `REPS` as it is at the call
            call.arguments["reps"] = REPS
        args, kwargs = call.args, call.kwargs
        saved = np.random.get_state()
        np.random.seed(SEED)
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", "random_state is deprecated", FutureWarning)
                # one seed, or equal scores, give degenerate resamples (nan spreads); MIN_SEEDS guards verdicts
                warnings.filterwarnings("ignore", "invalid value encountered", RuntimeWarning)
                warnings.filterwarnings("ignore", "Degrees of freedom <= 0", RuntimeWarning)
                return func(*args, **kwargs)
        finally:
            np.random.set_state(saved)

    return wrapper


def aggregate_intervals(scores: Mapping[str, np.ndarray], reps: int | None = None) -> dict[str, dict[str, float]]:
    """{arm: {iqm, iqm_low, iqm_high, mean, mean_low, mean_high}} over runs x tasks; each arm is
    bootstrapped on its own from the fixed random state, so its interval depends on its scores
    alone (not on which other arms, or how many seeds of them, the report holds)."""
    return {arm: _arm_intervals(x, reps=reps) for arm, x in scores.items()}


@_reproducible
def _arm_intervals(x: np.ndarray, reps: int | None = None) -> dict[str, float]:
    def both(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)])

    points, intervals = rly.get_interval_estimates({"arm": x}, both, reps=reps, random_state=_state())
    (point,), (interval,) = points.values(), intervals.values()
    return {"iqm": float(point[0]), "iqm_low": float(interval[0, 0]), "iqm_high": float(interval[1, 0]),
            "mean": float(point[1]), "mean_low": float(interval[0, 1]), "mean_high": float(interval[1, 1])}


@_reproducible
def paired_statistic(x: np.ndarray, y: np.ndarray, func: Callable[[np.ndarray, np.ndarray], float],
                     reps: int | None = None) -> tuple[float, float, float]:
    """(estimate, low, high) of func(x, y) with x and y resampled independently per task."""
    points, intervals = rly.get_interval_estimates({"pair": (x, y)}, lambda a, b: np.array([func(a, b)]),
                                                   reps=reps, random_state=_state())
    return float(points["pair"][0]), float(intervals["pair"][0, 0]), float(intervals["pair"][1, 0])


def probability_of_improvement(x: np.ndarray, y: np.ndarray, reps: int | None = None) -> tuple[float, float, float]:
    """P(X > Y) averaged over tasks (Mann-Whitney U / (n_x n_y)), with its interval."""
    return paired_statistic(x, y, metrics.probability_of_improvement, reps)


def std_ratio(x: np.ndarray, y: np.ndarray, reps: int | None = None) -> tuple[float, float, float]:
    """Std over runs of X's run means divided by Y's (below 1: X varies less), with its interval."""

    def ratio(a: np.ndarray, b: np.ndarray) -> float:
        spread_b = np.std(b.mean(axis=1), ddof=1)
        return float(np.std(a.mean(axis=1), ddof=1) / spread_b) if spread_b > 0 else np.inf

    return paired_statistic(x, y, ratio, reps)


def iqm(scores: np.ndarray) -> float:
    """The interquartile mean of `scores` (any shape), without an interval."""
    return float(metrics.aggregate_iqm(np.asarray(scores, dtype=float)))


@_reproducible
def iqm_curves(curves: Mapping[str, np.ndarray], reps: int | None = None) -> dict[str, np.ndarray]:
    """{arm: array (3, points)}: IQM over runs x tasks at each point, with its low and high bound."""
    out = {}
    for arm, scores in curves.items():
        def iqm_per_point(x: np.ndarray) -> np.ndarray:
            return np.array([metrics.aggregate_iqm(x[..., k]) for k in range(x.shape[-1])])

        points, intervals = rly.get_interval_estimates({arm: scores}, iqm_per_point, reps=reps, random_state=_state())
        out[arm] = np.vstack([points[arm], intervals[arm]])
    return out


@_reproducible
def mean_curves(curves: Mapping[str, np.ndarray], reps: int | None = None) -> dict[str, np.ndarray]:
    """{arm: array (3, points)}: mean over runs x tasks at each point, with its low and high bound."""
    points, intervals = rly.get_interval_estimates(dict(curves), lambda x: x.mean(axis=(0, 1)), reps=reps,
                                                   random_state=_state())
    return {arm: np.vstack([points[arm], intervals[arm]]) for arm in curves}


@_reproducible
def performance_profiles(scores: Mapping[str, np.ndarray], taus: np.ndarray,
                         reps: int | None = None) -> dict[str, np.ndarray]:
    """{arm: array (3, len(taus))}: fraction of (run, task) scores above each tau, with bounds."""
    profiles, intervals = rly.create_performance_profile(dict(scores), taus, reps=reps)
    return {arm: np.vstack([profiles[arm], intervals[arm]]) for arm in scores}


def verdict(low: float, high: float, threshold: float, higher_holds: bool = True) -> str:
    """'holds' when the interval lies wholly on the claimed side of `threshold`, 'does not hold'
    when wholly on the other side, else 'inconclusive at this budget'."""
    above, below = low > threshold, high < threshold
    if not higher_holds:
        above, below = below, above
    return "holds" if above else "does not hold" if below else "inconclusive at this budget"



MIN_SEEDS = 3
"""Fewest seeds per arm for a verdict; with fewer, bootstrap intervals are degenerate."""
TOO_FEW = f"inconclusive (fewer than {MIN_SEEDS} seeds)"


def seeded_verdict(seeds: int, low: float, high: float, threshold: float, higher_holds: bool = True) -> str:
    """`verdict`, or `TOO_FEW` while the fewest seeds of the arms compared are below `MIN_SEEDS`."""
    return TOO_FEW if seeds < MIN_SEEDS else verdict(low, high, threshold, higher_holds)
