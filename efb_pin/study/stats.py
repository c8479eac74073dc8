"""Paired statistics of the feedback effect.

Without and with feedback are run on the same trained network, the same recording and the
same trial seeds, so each trial of one is paired with the same trial of the other. The effect
of feedback on a metric is the mean of the paired differences (with − without). Its 95 %
confidence interval comes from a CLUSTER bootstrap: the trials of one (training seed,
recording) pair share a network and a reference and are not independent, so whole pairs are
resampled with replacement (10 000 resamples, seeded: the same data give the same interval),
and the percentile interval of the resampled mean differences is reported. "Helped in n of N"
counts the (seed, recording) pairs whose mean moved the right way (IoU up; distance and
angular error down).

Two different networks or upper layers share no trial to pair with; :func:`cluster_difference`
compares them by (training seed, character) cluster instead, the only thing they share.
"""

from __future__ import annotations

import numpy as np

__all__ = ["HIGHER_IS_BETTER", "cluster_difference", "paired_effect", "pooled"]

HIGHER_IS_BETTER = {"iou_2mm": True, "iou_4mm": True, "distance_mm": False, "angular_mse": False}


def pooled(docs: list[dict], metric: str) -> dict:
    """Mean ± std (population) of ``metric`` over every trial of ``docs``; ``n`` trials,
    ``n_diverged``; mean/std None when a value is missing (e.g. no ink: no distance)."""
    vals = [t.get(metric) for d in docs for t in d["trials"]]
    n_div = sum(1 for d in docs for t in d["trials"] if t.get("diverged"))
    if not vals:
        return {"mean": None, "std": None, "n": 0, "n_diverged": 0}
    if any(v is None for v in vals):
        return {"mean": None, "std": None, "n": len(vals), "n_diverged": n_div,
                "n_missing": sum(v is None for v in vals)}
    a = np.asarray(vals, dtype=float)
    return {"mean": float(a.mean()), "std": float(a.std()), "n": len(a), "n_diverged": n_div}


def _pairs(without: list[dict], with_: list[dict], metric: str) -> dict:
    """(seed, recording) -> array of paired differences over trials."""
    base = {(d["training"]["seed"], d["recording"]): d for d in without}
    out = {}
    for d in with_:
        k = (d["training"]["seed"], d["recording"])
        if k not in base:
            continue
        b = {t["seed"]: t.get(metric) for t in base[k]["trials"]}
        diffs = [t.get(metric) - b[t["seed"]] for t in d["trials"]
                 if t["seed"] in b and t.get(metric) is not None and b[t["seed"]] is not None]
        if diffs:
            out[k] = np.asarray(diffs, dtype=float)
    return out


def paired_effect(without: list[dict], with_: list[dict], metric: str, n_boot: int = 10_000,
                  seed: int = 0) -> dict:
    """The feedback effect on ``metric``: mean paired difference (with − without), its 95 %
    cluster-bootstrap interval, and in how many (seed, recording) pairs it helped."""
    pairs = _pairs(without, with_, metric)
    if not pairs:
        return {"mean": None, "ci95": [None, None], "helped": 0, "pairs": 0, "n": 0}
    keys = sorted(pairs)
    groups = [pairs[k] for k in keys]
    sums = np.array([g.sum() for g in groups])
    counts = np.array([len(g) for g in groups])
    mean = float(sums.sum() / counts.sum())
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(groups), size=(n_boot, len(groups)))
    boot = sums[idx].sum(axis=1) / counts[idx].sum(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    better = HIGHER_IS_BETTER.get(metric, True)
    helped = sum(1 for g in groups if (g.mean() > 0 if better else g.mean() < 0))
    return {"mean": mean, "ci95": [float(lo), float(hi)], "helped": int(helped),
            "pairs": len(groups), "n": int(counts.sum())}


def _cluster_means(docs: list[dict], metric: str) -> dict:
    """(training seed, character) -> mean of ``metric`` over the cluster's trials (every
    recording of the character pooled: a planned layer has one, a replayed cell three)."""
    vals: dict = {}
    for d in docs:
        k = (d["training"]["seed"], d["character"])
        vals.setdefault(k, []).extend(t.get(metric) for t in d["trials"]
                                      if t.get(metric) is not None)
    return {k: float(np.mean(v)) for k, v in vals.items() if v}


def cluster_difference(a: list[dict], b: list[dict], metric: str, n_boot: int = 10_000,
                       seed: int = 0) -> dict:
    """Mean of ``metric`` over ``a`` minus over ``b``, compared cluster by cluster: the
    clusters are the (training seed, character) pairs both have (different networks or
    upper layers share no trial, only the seed's index and the character); the 95 %
    interval resamples whole clusters (seeded, as :func:`paired_effect`). Returns
    ``{"mean", "ci95", "higher", "clusters"}`` (``higher``: clusters where ``a`` is higher)."""
    ma, mb = _cluster_means(a, metric), _cluster_means(b, metric)
    keys = sorted(set(ma) & set(mb))
    if not keys:
        return {"mean": None, "ci95": [None, None], "higher": 0, "clusters": 0}
    diffs = np.array([ma[k] - mb[k] for k in keys])
    rng = np.random.default_rng(seed)
    boot = diffs[rng.integers(0, len(diffs), size=(n_boot, len(diffs)))].mean(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {"mean": float(diffs.mean()), "ci95": [float(lo), float(hi)],
            "higher": int((diffs > 0).sum()), "clusters": len(keys)}
