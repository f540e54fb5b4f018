"""Elo fit: hand-computed two-player case, consistency over three players, stability."""

from __future__ import annotations

import math

import numpy as np
import pytest

from selfplay.arena.elo import ELO_PER_LOGIT, EloResult, expected_score, fit_elo


def test_expected_score():
    assert expected_score(0, 0) == pytest.approx(0.5)
    assert expected_score(400, 0) == pytest.approx(10 / 11)
    assert expected_score(400 * math.log10(3), 0) == pytest.approx(0.75)
    np.testing.assert_allclose(expected_score(np.array([0.0, 100.0]), 100.0) + expected_score(100.0, np.array([0.0, 100.0])), 1.0)


def test_two_players_75_percent_is_plus_190_8():
    # 75 of 100: logit ln 3, Elo 400 log10 3 = 190.85; Fisher information n p (1-p) = 18.75
    result = fit_elo([("a", "b", 75, 0, 25)], anchor="b", prior_draws=0)
    assert isinstance(result, EloResult) and result.names == ("a", "b")
    assert result.rating("a") == pytest.approx(400 * math.log10(3), abs=1e-6)
    assert result.rating("a") == pytest.approx(190.85, abs=0.01)
    assert result.rating("b") == 0.0
    se = ELO_PER_LOGIT / math.sqrt(100 * 0.75 * 0.25)
    assert result.stderr[0] == pytest.approx(se, rel=1e-9)  # ~40.1 Elo
    assert result.lower[0] == pytest.approx(result.rating("a") - 1.96 * se, abs=0.01)
    assert result.upper[0] == pytest.approx(result.rating("a") + 1.96 * se, abs=0.01)
    assert (result.lower[1], result.upper[1]) == (0.0, 0.0)  # the anchor


def test_draws_count_half_and_the_default_anchor_is_the_first_player():
    # 50 wins, 50 draws, 0 losses: 75 points of 100, the same as 75-25
    result = fit_elo([("a", "b", 50, 50, 0)], prior_draws=0)
    assert result.ratings[0] == 0.0
    assert result.rating("b") == pytest.approx(-400 * math.log10(3), abs=1e-6)


def test_prior_is_one_virtual_draw_per_pair():
    result = fit_elo([("a", "b", 75, 0, 25)], anchor="b")  # prior_draws=1
    s = 75.5 / 101
    assert result.rating("a") == pytest.approx(ELO_PER_LOGIT * math.log(s / (1 - s)), abs=1e-6)
    assert result.stderr[0] == pytest.approx(ELO_PER_LOGIT / math.sqrt(101 * s * (1 - s)), rel=1e-9)


def test_three_players_recover_consistent_ratings():
    true = {"x": 0.0, "y": 120.0, "z": 300.0}
    n = 1000.0
    results = []
    for a, b in [("x", "y"), ("y", "z"), ("z", "x")]:
        e = expected_score(true[a], true[b])
        draws = 0.2 * n
        results.append((a, b, e * n - draws / 2, draws, (1 - e) * n - draws / 2))
    result = fit_elo(results, prior_draws=0)
    for name, rating in true.items():
        assert result.rating(name) == pytest.approx(rating, abs=1e-6)
    # the fit does not depend on how the rows are written (order, side)
    flipped = [(b, a, l, d, w) for a, b, w, d, l in reversed(results)]
    again = fit_elo(flipped, anchor="x", prior_draws=0)
    for name in true:
        assert again.rating(name) == pytest.approx(result.rating(name), abs=1e-6)


def test_chain_errors_add_in_quadrature():
    # a-b and b-c only: c's rating relative to a is the sum of two independent estimates
    result = fit_elo([("a", "b", 60, 0, 40), ("b", "c", 30, 0, 10)], prior_draws=0)
    assert result.rating("b") == pytest.approx(-ELO_PER_LOGIT * math.log(1.5), abs=1e-6)
    assert result.rating("c") == pytest.approx(-ELO_PER_LOGIT * (math.log(1.5) + math.log(3)), abs=1e-6)
    se_ab = ELO_PER_LOGIT / math.sqrt(100 * 0.6 * 0.4)
    se_bc = ELO_PER_LOGIT / math.sqrt(40 * 0.75 * 0.25)
    assert result.stderr[2] == pytest.approx(math.hypot(se_ab, se_bc), rel=1e-9)


def test_symmetric_results_give_equal_ratings():
    results = [("a", "b", 10, 5, 10), ("b", "c", 7, 2, 7), ("c", "a", 3, 0, 3), ("a", "d", 4, 4, 4)]
    result = fit_elo(results)
    np.testing.assert_allclose(result.ratings, 0.0, atol=1e-9)
    assert np.all(result.upper[1:] > 0) and np.all(result.lower[1:] < 0)


def test_perfect_scores_stay_finite():
    result = fit_elo([("a", "b", 10, 0, 0)], anchor="b")
    assert result.rating("a") == pytest.approx(ELO_PER_LOGIT * math.log(10.5 / 0.5), abs=1e-6)  # ~ +529
    big = fit_elo([("champ", "x", 1000, 0, 0), ("x", "y", 30, 40, 30), ("champ", "y", 500, 0, 0)])
    assert np.all(np.isfinite(big.ratings)) and np.all(np.isfinite(big.lower))
    assert big.rating("x") < -1000 and big.rating("y") < -1000  # far below the champion, but finite
    with pytest.raises(ValueError, match="no finite maximum-likelihood ratings"):
        fit_elo([("a", "b", 10, 0, 0)], prior_draws=0)


def test_bad_input():
    with pytest.raises(ValueError, match="no results"):
        fit_elo([])
    with pytest.raises(ValueError, match="itself"):
        fit_elo([("a", "a", 1, 0, 0)])
    with pytest.raises(ValueError, match=">= 0"):
        fit_elo([("a", "b", -1, 0, 0)])
    with pytest.raises(ValueError, match="player_a, player_b"):
        fit_elo([("a", "b", 1, 0)])
    with pytest.raises(ValueError, match="anchor 'z' has no results"):
        fit_elo([("a", "b", 1, 0, 1)], anchor="z")
    with pytest.raises(ValueError, match="no games connect 'c', 'd' to 'a'"):
        fit_elo([("a", "b", 1, 0, 1), ("c", "d", 1, 0, 1)])


def test_format_table():
    table = fit_elo([("ckpt_000100", "ckpt_000000", 75, 0, 25)], anchor="ckpt_000000").format_table()
    lines = table.splitlines()
    assert lines[0].split()[:3] == ["rank", "player", "elo"]
    assert lines[1].split()[:3] == ["1", "ckpt_000100", "+188.6"]  # 400 log10(75.5 / 25.5) with the virtual draw
    assert lines[2].split()[:3] == ["2", "ckpt_000000", "+0.0"]
    assert "[" in lines[1] and "]" in lines[1]
