"""The paper's claims (Sec. V), each with our measurement, its interval and a verdict.

The one module that knows the paper: its algorithm pair (TD3 against PPO), its figures and the
budget of its own study. The paper's "about 22" is, in this model, what UAVs reach once on
station (hover_oracle holds about that after arrival, while no controller reaches it as an
episode average from the evaluation starts), so "TD3 evaluates near 22" is judged on the
on-station R_fair, against hover_oracle's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from uav_marl.evaluation_targets import TARGET_FRACTION
from uav_marl.study import stats
from uav_marl.study.collect import ON_STATION, StudyData, aggregate, pooled_reference, score_matrix
from uav_marl.study.spec import load_spec
from uav_marl.train.config import TrainConfig, make_train_config

PAPER = {"td3_r_fair": 22.0, "ppo_r_fair": 16.0, "band": 1.0}
"""The paper's evaluation R_fair (Fig. 2 d: TD3 about 22, PPO about 16) and the tolerance (+-)
within which our interval must lie for "near" to hold."""
PAPER_PAIR = ("td3", "ppo")
"""The algorithms the paper compares, the first its winner."""
PAPER_PRESET = "paper"
"""The training preset of the paper's budget."""
MODES = ("centralized", "shared")
"""The modes the claims are judged in (the paper's setting is centralized)."""
TRAINING_REWARD_NOTE = ("Training reward is that of each algorithm's behaviour policy (TD3: the actor plus its "
                        "decaying Gaussian noise; PPO: its stochastic policy), as in the paper's Fig. 2(a); every "
                        "other row uses the final models' deterministic actions.")
COLUMNS = ["mode", "claim", "measurement", "verdict"]


def _fmt(value: float, low: float | None = None, high: float | None = None, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    text = f"{value:.{digits}g}"
    return text if low is None else f"{text} [{low:.{digits}g}, {high:.{digits}g}]"


def _iqm(values: Mapping[str, float]) -> str:
    return _fmt(values["iqm"], values["iqm_low"], values["iqm_high"])


def _reached(rows: pd.DataFrame) -> str:
    return f"{int(rows['reached'].sum())}/{len(rows)}"


def arm_of(data: StudyData, algo: str, mode: str) -> str | None:
    """The one arm training `algo` in `mode` (None if there is none, or several)."""
    found = [arm for arm in data.arms if (data.arm_config(arm).run.algo, data.arm_config(arm).run.mode) == (algo, mode)]
    return found[0] if len(found) == 1 else None


def _pair(data: StudyData, mode: str) -> tuple[str, str] | None:
    x, y = (arm_of(data, algo, mode) for algo in PAPER_PAIR)
    return (x, y) if x and y else None


def near_verdict(values: Mapping[str, float], target: float, band: float = PAPER["band"]) -> str:
    """'holds' if the IQM interval lies within target +- band, 'does not hold' if it misses the
    band entirely, else inconclusive."""
    if values["iqm_high"] < target - band or values["iqm_low"] > target + band:
        return "does not hold"
    inside = values["iqm_low"] >= target - band and values["iqm_high"] <= target + band
    return "holds" if inside else "inconclusive at this budget"


def on_station_targets(hover_on_station: float) -> tuple[float, float]:
    """(TD3's, PPO's) on-station targets: hover_oracle's on-station R_fair for TD3 (the paper's 22
    is that ceiling), and the paper's gap below it for PPO (22 - 16)."""
    return hover_on_station, hover_on_station - (PAPER["td3_r_fair"] - PAPER["ppo_r_fair"])


def _near_on_station(data: StudyData, arm: str, values: Mapping[str, float], target: float) -> str:
    """`near_verdict` of an arm's pooled on-station IQM, or why it cannot be given."""
    on, seeds = int(values["seeds"]), data.seeds_of(arm)
    if on == 0:
        return "does not hold (never on station in every scenario)"
    if min(on, seeds) < stats.MIN_SEEDS:
        return stats.TOO_FEW
    return near_verdict(values, target)


def _near_claim(data: StudyData, mode: str, pair: tuple[str, str], aggregates: pd.DataFrame,
                references: pd.DataFrame) -> dict[str, str]:
    td3, ppo = pair
    band = PAPER["band"]
    hover_on = pooled_reference(references, "hover_oracle", ON_STATION)
    claim = (f"TD3 evaluates near {PAPER['td3_r_fair']:g} and PPO near {PAPER['ppo_r_fair']:g} "
             "(R_fair on station, against hover_oracle's)")
    average = (f"episode averages: TD3 {_iqm(aggregate(aggregates, td3))}, PPO {_iqm(aggregate(aggregates, ppo))}")
    if math.isnan(hover_on):
        return {"mode": mode, "claim": claim, "verdict": "not judged (hover_oracle never on station)",
                "measurement": f"hover_oracle never comes on station in every scenario of these episodes; {average}"}
    targets = on_station_targets(hover_on)
    values = [aggregate(aggregates, arm, ON_STATION) for arm in pair]
    verdicts = [_near_on_station(data, arm, v, t) for arm, v, t in zip(pair, values, targets, strict=True)]
    combined = (stats.TOO_FEW if stats.TOO_FEW in verdicts else
                "does not hold" if any(v.startswith("does not hold") for v in verdicts) else
                "holds" if verdicts == ["holds", "holds"] else "inconclusive at this budget")
    seeds = [f"{int(v['seeds'])}/{data.seeds_of(arm)} seeds" for arm, v in zip(pair, values, strict=True)]
    return {"mode": mode, "claim": claim, "verdict": combined,
            "measurement": f"IQM on-station R_fair TD3 {_iqm(values[0])} ({seeds[0]}; {verdicts[0]}), PPO "
                           f"{_iqm(values[1])} ({seeds[1]}; {verdicts[1]}); targets: TD3 hover_oracle's "
                           f"{targets[0]:.1f}, PPO {PAPER['td3_r_fair'] - PAPER['ppo_r_fair']:g} below it, "
                           f"{targets[1]:.1f}; 'near' = interval within +-{band:g}; {average}"}


def paper_claims(data: StudyData, ttt: pd.DataFrame, aggregates: pd.DataFrame,
                 references: pd.DataFrame) -> pd.DataFrame:
    """Each claim of the paper's Sec. V with our measurement, its interval and a verdict, per
    mode (the paper's setting is centralized), plus centralized vs shared per algorithm."""
    rows = []
    tails = data.train_tail.set_index(["arm", "seed"])

    def tail_matrix(arm: str, column: str, sign: float = 1.0) -> np.ndarray:
        return sign * tails.loc[arm][column].to_numpy(dtype=np.float64)[:, None]

    for mode in MODES:
        pair = _pair(data, mode)
        if pair is None:
            continue
        td3, ppo = pair
        seeds = min(data.seeds_of(arm) for arm in pair)
        p, lo, hi = stats.probability_of_improvement(tail_matrix(td3, "train_reward"), tail_matrix(ppo, "train_reward"))
        q, qlo, qhi = stats.probability_of_improvement(tail_matrix(td3, "train_reward_std", -1),
                                                       tail_matrix(ppo, "train_reward_std", -1))
        v1, v2 = stats.seeded_verdict(seeds, lo, hi, 0.5), stats.seeded_verdict(seeds, qlo, qhi, 0.5)
        rows.append({"mode": mode, "claim": "TD3 trains to a higher, steadier reward (about 0.65)",
                     "measurement": f"P(TD3 higher training reward, last 10% of episodes) = {_fmt(p, lo, hi, 2)}; "
                                    f"P(TD3 steadier: lower std there) = {_fmt(q, qlo, qhi, 2)}; TD3 reward "
                                    f"{tails.loc[td3]['train_reward'].mean():.3f}, PPO "
                                    f"{tails.loc[ppo]['train_reward'].mean():.3f}",
                     "verdict": v1 if v1 == v2 else ("does not hold" if "does not hold" in (v1, v2)
                                                     else "inconclusive at this budget")})
        rows.append(_near_claim(data, mode, pair, aggregates, references))
        t = ttt.set_index(["arm", "seed"])
        faster_x = -t.loc[td3]["episodes"].to_numpy(dtype=np.float64)[:, None]
        faster_y = -t.loc[ppo]["episodes"].to_numpy(dtype=np.float64)[:, None]
        p, lo, hi = stats.probability_of_improvement(faster_x, faster_y)
        rows.append({"mode": mode, "claim": "TD3 converges faster",
                     "measurement": f"P(TD3 reaches {TARGET_FRACTION:.0%} of hover_oracle in fewer episodes) = "
                                    f"{_fmt(p, lo, hi, 2)}; reached: TD3 {_reached(t.loc[td3])}, PPO "
                                    f"{_reached(t.loc[ppo])} seeds",
                     "verdict": stats.seeded_verdict(seeds, lo, hi, 0.5)})
        r, lo, hi = stats.std_ratio(score_matrix(data.scores, td3), score_matrix(data.scores, ppo))
        rows.append({"mode": mode, "claim": "TD3 varies less across initializations (seeds)",
                     "measurement": f"std over seeds of final R_fair, TD3 / PPO = {_fmt(r, lo, hi, 2)}",
                     "verdict": stats.seeded_verdict(seeds, lo, hi, 1.0, higher_holds=False)})
    for algo in PAPER_PAIR:
        x, y = arm_of(data, algo, "centralized"), arm_of(data, algo, "shared")
        if x and y:
            p, lo, hi = stats.probability_of_improvement(score_matrix(data.scores, x), score_matrix(data.scores, y))
            outcome = {"holds": "centralized better", "does not hold": "shared better",
                       stats.TOO_FEW: stats.TOO_FEW}.get(
                stats.seeded_verdict(min(data.seeds_of(x), data.seeds_of(y)), lo, hi, 0.5),
                "no clear difference (inconclusive)")
            rows.append({"mode": "ours", "claim": f"{algo.upper()}: centralized vs parameter-shared",
                         "measurement": f"P(centralized > shared, pooled final R_fair) = {_fmt(p, lo, hi, 2)}",
                         "verdict": outcome})
    return pd.DataFrame(rows, columns=COLUMNS)


def unreachable_note(data: StudyData, aggregates: pd.DataFrame, references: pd.DataFrame) -> str:
    """What no policy reaches, in one paragraph: the paper's TD3 figure as an episode average
    from the evaluation starts, against what hover_oracle holds on station."""
    target = PAPER["td3_r_fair"]
    averages = {policy: pooled_reference(references, policy, "r_fair") for policy in references["policy"].unique()}
    averages |= {arm: aggregate(aggregates, arm)["iqm"] for arm in data.arms}
    best = max(averages, key=lambda name: averages[name])
    hover_average = averages["hover_oracle"]
    hover_on = pooled_reference(references, "hover_oracle", ON_STATION)
    on_station = ("hover_oracle never comes on station in every scenario of these episodes, so no on-station "
                  "figure can be judged" if math.isnan(hover_on) else
                  f"hover_oracle holds {hover_on:.1f} once on station, which is what the paper's figure is in this "
                  "model and what the claim is judged on")
    if averages[best] >= target:
        return (f"{best} reaches the paper's {target:g} as an episode average ({averages[best]:.1f}, pooled); "
                f"hover_oracle averages {hover_average:.1f}, and {on_station}.")
    return (f"No policy here, learned or hand-made, reaches the paper's {target:g} as an episode average from the "
            f"evaluation starts: the highest is {best}'s {averages[best]:.1f} (pooled; learned arms by IQM), and "
            f"hover_oracle averages {hover_average:.1f}, as the UAVs first have to fly to their hotspots; "
            f"{on_station}.")


def paper_budget() -> str:
    """The paper preset's budget in words: episodes, worlds, TD3's update ratio."""
    paper = make_train_config(PAPER_PRESET)
    worlds = "one world" if paper.run.num_worlds == 1 else f"{paper.run.num_worlds} worlds"
    ratio = paper.td3.update_to_data
    updates = "one update" if ratio == 1 else f"{ratio:g} updates"
    return f"{paper.run.episodes:,} episodes of {worlds}, TD3 at {updates} per transition"


def paper_trial_config(config: TrainConfig) -> tuple[TrainConfig, str]:
    """The config a trial of `config`'s algorithm and mode has at the paper's budget, and where it
    comes from: the `paper` study's arm of that algorithm and mode (its TD3 makes one update per
    transition of one world), else the `paper` training preset with that algorithm and mode."""
    paper = load_spec(PAPER_PRESET)
    for arm in paper.arms:
        candidate = paper.arm_config(arm, seed=0)
        if (candidate.run.algo, candidate.run.mode) == (config.run.algo, config.run.mode):
            return candidate, f"the `paper` study's {arm}"
    return (make_train_config(PAPER_PRESET, run__algo=config.run.algo, run__mode=config.run.mode),
            "the `paper` preset")


def paper_cost_estimate(data: StudyData) -> pd.DataFrame:
    """Estimated wall-clock of one trial per arm at the paper's budget, on the machines its trials ran on: the
    `paper` study's trial of the arm's algorithm and mode (`paper_trial_config`), scaled from the rate
    the arm's trials measured (their median, copied trials included) in what its algorithm's cost
    grows with (`Algorithm.cost_basis`: gradient updates for off-policy algorithms, environment
    steps otherwise)."""
    rows = []
    for arm in data.arms:
        spent = data.budgets[data.budgets["arm"] == arm]
        at_paper_budget, source = paper_trial_config(data.arm_config(arm))
        cost = at_paper_budget.algorithm.cost_basis(at_paper_budget)
        per_second = (spent[cost.measured] / spent["wall_seconds"]).median()
        hours = cost.planned / per_second / 3600
        rows.append({"arm": arm, "paper episodes": at_paper_budget.run.episodes,
                     "estimated hours per trial": f"{hours:.1f}",
                     "basis": f"{per_second:.0f} {cost.unit}/s measured, {cost.planned:.3g} {cost.unit} ({source})"})
    return pd.DataFrame(rows)
