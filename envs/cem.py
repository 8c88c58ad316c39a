"""The cross-entropy method over a box of parameters, for tuning motions by batch rollouts.

A search space maps names to ranges; candidates live in the unit cube [0, 1]^n and are scaled into the
ranges. Each generation samples a population around the mean (the mean itself is always a candidate,
so that a generation never loses the best guess), scores all of it in one call (one MJX batch, or a
pool of C-engine processes), and refits the mean and spread to the elite. Randomness only from `rng`.
"""

from __future__ import annotations

import json
from typing import Callable, NamedTuple

import numpy as np
from tqdm import tqdm

MIN_STD = 0.02  # the spread never collapses below this fraction of a range


class Result(NamedTuple):
    score: float  # the best candidate's score
    values: dict  # its parameters, by name, scaled into their ranges
    parts: dict  # the parts of its score (speeds, distances, fall fraction, ...)
    history: list  # one dict per generation


def to_values(unit: np.ndarray, search: dict) -> dict:
    """Candidates [P, n] in the unit cube -> {name: [P] values in its range}."""
    unit = np.clip(unit, 0, 1)
    return {name: lo + (hi - lo) * unit[:, i] for i, (name, (lo, hi)) in enumerate(search.items())}


def to_unit(values: dict, search: dict) -> np.ndarray:
    """{name: value} -> a point [n] of the unit cube (clipped into the ranges)."""
    return np.clip([(values[name] - lo) / (hi - lo) for name, (lo, hi) in search.items()], 0, 1)


def cross_entropy(evaluate: Callable, search: dict, start: dict, rng: np.random.Generator, population: int,
                  generations: int, elite: float = 0.1, std: float = 0.25) -> Result:
    """Maximise `evaluate(values, generation) -> (scores [P], parts {name: [P]}, info {name: float})` over
    the ranges of `search`, starting from the values `start` (by name) with the spread `std` (a fraction
    of each range). `info` (timings, throughput) goes into the history as it is."""
    if population < 2 or generations < 1 or not 0 < elite <= 1:
        raise ValueError(f"cem: population >= 2, generations >= 1, elite in (0, 1]; got {population}, "
                         f"{generations}, {elite}")
    mean, spread = to_unit(start, search), np.full(len(search), std)
    best = Result(-np.inf, {}, {}, [])
    history = []
    for generation in tqdm(range(generations), desc="generations"):
        unit = np.clip(mean + spread * rng.standard_normal((population, len(search))), 0, 1)
        unit[0] = mean
        values = to_values(unit, search)
        scores, parts, info = evaluate(values, generation)
        order = np.argsort(-scores)
        kept = unit[order[: max(2, int(elite * population))]]
        mean, spread = kept.mean(axis=0), np.maximum(kept.std(axis=0), MIN_STD)
        top = order[0]
        if scores[top] > best.score:
            best = Result(float(scores[top]), {k: float(v[top]) for k, v in values.items()},
                          {k: float(v[top]) for k, v in parts.items()}, [])
        history.append({"generation": generation, "best_score": float(scores[top]),
                        "mean_score": float(np.mean(scores)), **info, **{k: float(v[top]) for k, v in parts.items()}})
        tqdm.write(json.dumps(history[-1]))
    return best._replace(history=history)
