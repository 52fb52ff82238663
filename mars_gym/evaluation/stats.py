"""How sure a comparison is: the paired geometric-mean ratio of poses and its bootstrap interval.

Two agents are compared on the maps and start seeds both ran (paired: same map, same start).
Per map, the ratio of their mean poses over those seeds; over maps, the geometric mean of the
ratios (a ratio of 0.5 on one map and 2 on another cancel out, as they should). Its 95 %
interval comes from a two-level bootstrap, both levels drawn by ``scipy.stats.bootstrap``: the
seeds of each map are resampled in pairs (the map's log ratio, one draw per replicate), then
the maps are resampled, each drawn map bringing its draw of that replicate.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = ["Paired", "RatioSummary", "paired_poses", "ratio_summary"]

CONFIDENCE = 0.95
N_RESAMPLES = 10_000


@dataclass(frozen=True)
class Paired:
    """One map's paired episodes: poses of the agent and of the reference, seed by seed."""

    map: str
    seeds: tuple[int, ...]
    agent: np.ndarray
    reference: np.ndarray

    @property
    def log_ratio(self) -> float:
        return math.log(self.agent.mean() / self.reference.mean())


@dataclass(frozen=True)
class RatioSummary:
    maps: int
    episodes: int
    geomean: float
    ci95: tuple[float, float] | None  # None when it cannot be computed (fewer than two seeds)
    win_rate: float  # share of paired episodes with fewer poses than the reference (ties: half)
    worst: float  # the highest per-map ratio
    worst_map: str


def paired_poses(rows: list[dict], agent: str, reference: str, map_key: str = "map") -> list[Paired]:
    """Per map (``row[map_key]``), the seeds both agents finished without error, in seed order."""
    by: dict[tuple[str, str], dict[int, float]] = defaultdict(dict)
    for r in rows:
        if r["agent"] in (agent, reference) and not r.get("error"):
            by[(r[map_key], r["agent"])][int(r["seed"])] = float(r["poses"])
    out = []
    for m in sorted({k[0] for k in by}):
        a, b = by.get((m, agent), {}), by.get((m, reference), {})
        seeds = tuple(sorted(set(a) & set(b)))
        if seeds:
            out.append(Paired(m, seeds, np.array([a[s] for s in seeds]), np.array([b[s] for s in seeds])))
    return out


def _log_mean_ratio(a, b, axis=-1):
    return np.log(np.mean(a, axis=axis) / np.mean(b, axis=axis))


def ratio_summary(pairs: list[Paired], n_resamples: int = N_RESAMPLES, seed: int = 0) -> RatioSummary:
    """The geometric-mean ratio agent / reference over ``pairs`` with its 95 % interval."""
    if not pairs:
        raise ValueError("ratio_summary: no paired episodes")
    logs = np.array([p.log_ratio for p in pairs])
    a = np.concatenate([p.agent for p in pairs])
    b = np.concatenate([p.reference for p in pairs])
    win_rate = float(np.mean((a < b) + 0.5 * (a == b)))
    worst = int(np.argmax(logs))
    ci = None
    if min(len(p.seeds) for p in pairs) >= 2:
        rng = np.random.default_rng(seed)
        # level 1: per map, n_resamples draws of its log ratio from its seeds, resampled in pairs
        inner = [stats.bootstrap((p.agent, p.reference), _log_mean_ratio, paired=True, vectorized=True,
                                 n_resamples=n_resamples, method="percentile", confidence_level=CONFIDENCE,
                                 random_state=rng) for p in pairs]
        draws = np.stack([res.bootstrap_distribution for res in inner])  # (maps, n_resamples)
        replicate = np.arange(n_resamples)[:, None]

        def mean_log_ratio(maps, axis=-1):
            maps = np.asarray(maps, dtype=np.intp)
            if maps.ndim == 1:  # the sample itself: its point estimate
                return logs[maps].mean()
            if maps.shape != (n_resamples, len(pairs)):
                raise RuntimeError(f"unexpected resample batch {maps.shape}")  # one batch holds every replicate
            # level 2: replicate i draws maps; each drawn map brings its level-1 draw i
            return draws[maps, replicate].mean(axis=axis)

        res = inner[0] if len(pairs) == 1 else stats.bootstrap(  # one map: its seeds are all there is
            (np.arange(len(pairs)),), mean_log_ratio, vectorized=True, batch=n_resamples,
                              n_resamples=n_resamples, method="percentile", confidence_level=CONFIDENCE,
                              random_state=rng)
        ci = (float(np.exp(res.confidence_interval.low)), float(np.exp(res.confidence_interval.high)))
    return RatioSummary(maps=len(pairs), episodes=int(a.size), geomean=float(np.exp(logs.mean())), ci95=ci,
                        win_rate=win_rate, worst=float(np.exp(logs[worst])), worst_map=pairs[worst].map)
