"""Elo ratings with 95% intervals, fitted over all pairs of players at once (Bradley-Terry).

Model: player i scores against player j with probability ``sigmoid(r_i - r_j)`` (ratings in
logits); a draw counts as half a win for each side, the usual approach (it treats a draw as
carrying as much information as a decisive game, which slightly narrows the intervals). The
ratings maximise the likelihood of all results together, by Newton's method, so a player's
rating uses every game, including those between other players.

Anchor: one player's rating is fixed at 0 (the first player named in the results unless
``anchor`` names another), so ratings read as "Elo above the anchor"; in a training run the
anchor is naturally the first checkpoint. The anchor's interval is [0, 0]; the others' are
relative to it.

Prior: ``prior_draws`` virtual draws (default 1) are added to every pair that played at least
one game, as BayesElo does. They keep the fit finite when a player won or lost every game
(10-0 reads as 10.5 of 11, +529 Elo, instead of infinity) and pull small lopsided samples
slightly toward equality; with many games their effect vanishes. ``prior_draws=0`` gives the
plain maximum-likelihood fit, which exists only if no group of players won (or lost) every
game against the rest; otherwise it raises.

Scale: Elo = logit * 400 / ln 10 (a 10x odds ratio per 400 points). Standard errors come from
the inverse Fisher information with the anchor held fixed (virtual draws included);
95% intervals are rating +- 1.96 SE.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Hashable, Iterable, Sequence

import numpy as np

__all__ = ["ELO_PER_LOGIT", "Z_95", "EloResult", "fit_elo", "expected_score"]

ELO_PER_LOGIT = 400.0 / math.log(10.0)
"""Elo points per unit of logit (about 173.7)."""

Z_95 = 1.959963984540054
"""Two-sided 95% quantile of the standard normal."""


@dataclass(frozen=True, eq=False)
class EloResult:
    """Fitted ratings; arrays are in the order of ``names`` (first appearance in the results)."""

    names: tuple  # [P] player names, first appearance order; names[i] is the anchor where ratings[i] == 0 exactly
    ratings: np.ndarray  # [P] float64, Elo relative to the anchor (the anchor is 0)
    lower: np.ndarray  # [P] float64, lower end of the 95% interval (ratings - 1.96 SE)
    upper: np.ndarray  # [P] float64, upper end of the 95% interval (ratings + 1.96 SE)

    @property
    def stderr(self) -> np.ndarray:
        """[P] float64, the standard error of each rating (0 for the anchor)."""
        return (self.upper - self.lower) / (2.0 * Z_95)

    def rating(self, name: Hashable) -> float:
        """The rating of one player."""
        return float(self.ratings[self.names.index(name)])

    def format_table(self) -> str:
        """The players by decreasing rating, one line each, with their 95% intervals."""
        order = np.argsort(-self.ratings, kind="stable")
        width = max([len("player")] + [len(str(n)) for n in self.names])
        lines = [f"{'rank':>4}  {'player':<{width}}  {'elo':>7}  {'95% interval':>18}"]
        for rank, i in enumerate(order, start=1):
            lines.append(f"{rank:>4}  {str(self.names[i]):<{width}}  {self.ratings[i]:>+7.1f}  "
                         f"[{self.lower[i]:>+7.1f}, {self.upper[i]:>+7.1f}]")
        return "\n".join(lines)


def expected_score(ra, rb):
    """Expected score of a player rated ``ra`` against one rated ``rb`` (Elo; arrays broadcast)."""
    return 1.0 / (1.0 + np.power(10.0, (np.asarray(rb, dtype=float) - np.asarray(ra, dtype=float)) / 400.0))


def _tally(results: Iterable[Sequence]) -> tuple[list, np.ndarray, np.ndarray]:
    """Names in first-appearance order, points scored ``S[i, j]`` by i against j, games ``N``."""
    names: list = []
    index: dict = {}
    rows = []
    for row in results:
        if len(row) != 5:
            raise ValueError(f"a result is (player_a, player_b, wins_a, draws, losses_a), got {row!r}")
        a, b, wins, draws, losses = row
        if a == b:
            raise ValueError(f"a result pairs player {a!r} with itself")
        counts = [float(x) for x in (wins, draws, losses)]
        if not all(math.isfinite(x) and x >= 0 for x in counts):
            raise ValueError(f"wins, draws and losses must be finite and >= 0, got {row!r}")
        for name in (a, b):
            if name not in index:
                index[name] = len(names)
                names.append(name)
        rows.append((index[a], index[b], *counts))
    if not names:
        raise ValueError("no results to rate")
    points = np.zeros((len(names), len(names)))
    games = np.zeros_like(points)
    for i, j, wins, draws, losses in rows:
        points[i, j] += wins + draws / 2
        points[j, i] += losses + draws / 2
        games[i, j] += wins + draws + losses
        games[j, i] += wins + draws + losses
    return names, points, games


def _reachable(adjacency: np.ndarray, start: int) -> np.ndarray:
    """[P] bool: the players reachable from ``start`` along True entries of ``adjacency``."""
    seen = np.zeros(len(adjacency), dtype=bool)
    seen[start] = True
    frontier = [start]
    while frontier:
        nxt = np.flatnonzero(adjacency[frontier].any(axis=0) & ~seen)
        seen[nxt] = True
        frontier = list(nxt)
    return seen


def _log_likelihood(r: np.ndarray, points: np.ndarray) -> float:
    diff = r[:, None] - r[None, :]
    return float(-(points * np.logaddexp(0.0, -diff)).sum())  # sum of S_ij log sigmoid(r_i - r_j)


def _information(r: np.ndarray, games: np.ndarray) -> np.ndarray:
    """[P, P] Fisher information (minus the Hessian of the log-likelihood), in logits."""
    p = 1.0 / (1.0 + np.exp(-(r[:, None] - r[None, :])))
    weight = games * p * (1.0 - p)
    return np.diag(weight.sum(axis=1)) - weight


def fit_elo(results: Iterable[Sequence], *, anchor: Hashable | None = None,
            prior_draws: float = 1.0, max_iterations: int = 100) -> EloResult:
    """Fits Elo ratings to the results of any number of players.

    Args:
      results: rows ``(player_a, player_b, wins_a, draws, losses_a)``; a pair may appear in
        several rows and in either order (they add up). Counts may be fractional.
      anchor: the player rated 0; default the first player named in ``results``.
      prior_draws: virtual draws added to each pair that played (0 = plain maximum likelihood).
      max_iterations: Newton iterations at most (it converges in a handful).

    Returns:
      EloResult with ratings relative to the anchor and 95% intervals.

    Raises:
      ValueError: malformed results, an unknown anchor, players not connected to the anchor
        by games, or (with ``prior_draws=0``) results with no finite maximum-likelihood fit.
    """
    if not math.isfinite(prior_draws) or prior_draws < 0:
        raise ValueError(f"prior_draws must be finite and >= 0, got {prior_draws!r}")
    names, points, games = _tally(results)
    if anchor is None:
        anchor = names[0]
    if anchor not in names:
        raise ValueError(f"anchor {anchor!r} has no results; players: {', '.join(map(repr, names))}")
    a = names.index(anchor)

    connected = _reachable(games > 0, a)
    if not connected.all():
        lost = [names[i] for i in np.flatnonzero(~connected)]
        raise ValueError(f"no games connect {', '.join(map(repr, lost))} to {anchor!r}: "
                         f"their ratings relative to it are undefined")
    played = games > 0
    points = points + played * (prior_draws / 2)
    games = games + played * prior_draws
    beaten = points > 0  # i -> j: i scored against j
    if not (_reachable(beaten, a).all() and _reachable(beaten.T, a).all()):
        raise ValueError("no finite maximum-likelihood ratings: some players won (or lost) every "
                         "game against the rest; use prior_draws > 0")

    free = np.arange(len(names)) != a
    r = np.zeros(len(names))
    for _ in range(max_iterations):
        p = 1.0 / (1.0 + np.exp(-(r[:, None] - r[None, :])))
        gradient = (points - games * p).sum(axis=1)
        step = np.linalg.solve(_information(r, games)[np.ix_(free, free)], gradient[free])
        before, t = _log_likelihood(r, points), 1.0
        while t > 1e-10:  # damped Newton: halve the step until the likelihood does not fall
            trial = r.copy()
            trial[free] += t * step
            if _log_likelihood(trial, points) >= before - 1e-12 * abs(before):
                break
            t /= 2
        r = trial
        if np.max(np.abs(t * step)) < 1e-12:
            break

    covariance = np.linalg.inv(_information(r, games)[np.ix_(free, free)])
    se = np.zeros(len(names))
    se[free] = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    ratings = r * ELO_PER_LOGIT
    half = Z_95 * se * ELO_PER_LOGIT
    return EloResult(names=tuple(names), ratings=ratings, lower=ratings - half, upper=ratings + half)
