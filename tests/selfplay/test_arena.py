"""Arena: colours alternate, results add up, a perfect player never loses, Elo fits the results,
player specs are parsed or refused with one-line errors."""

import numpy as np
import pytest

import games
from selfplay.arena.matches import (Player, RandomPlayer, SearchPlayer, parse_player, play_match,
                                    player_simulations, round_robin)
from selfplay.arena.elo import expected_score


class FirstLegal:
    """Deterministic: always the lowest legal action; records what it was asked (a Player by
    structure)."""

    def __init__(self, name):
        self.name = name
        self.calls = []  # per call: number of stones on each board handed over

    def choose(self, states, rng):
        self.calls.append([int((~s.legal_actions_mask()).sum()) for s in states])
        return np.asarray([int(np.flatnonzero(s.legal_actions_mask())[0]) for s in states])


@pytest.fixture(scope="module")
def tictactoe():
    return games.make("tictactoe")


def test_players_are_the_engines():
    """selfplay.arena.matches re-exports the engine's players (train and the CLI import them here)."""
    import engine

    assert (Player, RandomPlayer, SearchPlayer) == (engine.Player, engine.RandomPlayer,
                                                    engine.SearchPlayer)
    assert isinstance(FirstLegal("fixed"), Player)


@pytest.mark.parametrize("num_games", [4, 5])
def test_colours_alternate_and_counts_add_up(tictactoe, num_games):
    # Lowest-legal against lowest-legal: X plays 0, 2, 4, 6 and wins on the 2-4-6 diagonal,
    # so whoever moves first wins. `first` moves first in games 0, 2, 4, ...
    first, second = FirstLegal("a"), FirstLegal("b")
    result = play_match(tictactoe, first, second, num_games, np.random.default_rng(0))
    assert (result.first, result.second) == ("a", "b")
    assert result.wins == (num_games + 1) // 2
    assert result.losses == num_games // 2
    assert result.draws == 0
    assert result.games == result.wins + result.draws + result.losses == num_games
    # first's first call: only the even games, all on the empty board; second's first call:
    # the odd games on the empty board and the even ones after first's opening move
    assert first.calls[0] == [0] * ((num_games + 1) // 2)
    assert sorted(second.calls[0]) == [0] * (num_games // 2) + [1] * ((num_games + 1) // 2)


def test_random_openings_are_shared_by_colour_swapped_pairs(tictactoe):
    # With a shared opening and colours swapped, two identical deterministic players play the
    # same game twice from each opening, once from each seat: a win for one is a loss in the other.
    first, second = FirstLegal("a"), FirstLegal("b")
    result = play_match(tictactoe, first, second, 8, np.random.default_rng(3), opening_plies=2)
    assert result.games == 8
    assert result.wins == result.losses  # each opening's two games mirror each other
    # no call ever sees the empty board: both games of a pair start after 2 random moves
    assert min(min(c) for c in first.calls + second.calls) >= 2


def test_minimax_never_loses_to_random(tictactoe):
    from games.minimax import MinimaxPlayer

    result = play_match(tictactoe, MinimaxPlayer(), RandomPlayer(), 20, np.random.default_rng(1))
    assert result.losses == 0
    assert result.games == 20
    assert result.wins > 0


def test_round_robin_elo_fits_the_pair_results(tictactoe):
    spec = ["random", "minimax", "mcts:8"]
    players = [parse_player(s, tictactoe, default_simulations=8) for s in spec]
    results, elo = round_robin(tictactoe, players, 6, np.random.default_rng(2), opening_plies=1)
    assert [(r.first, r.second) for r in results] == [("random", "minimax"), ("random", "mcts:8"),
                                                      ("minimax", "mcts:8")]
    assert all(r.games == 6 for r in results)
    assert list(elo.names) == spec
    assert elo.rating("random") == 0.0  # anchored at the first player
    assert elo.rating("minimax") > elo.rating("random")
    assert all(elo.lower[i] <= elo.ratings[i] <= elo.upper[i] for i in range(3))
    # Bradley-Terry fit with one virtual draw per pair: each player's expected points over all
    # its games equal the points it scored (the likelihood's stationarity condition).
    index = {name: i for i, name in enumerate(elo.names)}
    scored, expected = np.zeros(3), np.zeros(3)
    for r in results:
        a, b = index[r.first], index[r.second]
        n = r.games + 1
        p = expected_score(elo.ratings[a], elo.ratings[b])
        scored[a] += r.wins + r.draws / 2 + 0.5
        scored[b] += r.losses + r.draws / 2 + 0.5
        expected[a] += n * p
        expected[b] += n * (1 - p)
    np.testing.assert_allclose(expected, scored, atol=1e-6)


def test_two_player_elo_is_the_logit_of_the_score(tictactoe):
    players = [RandomPlayer("r1"), FirstLegal("fixed")]
    results, elo = round_robin(tictactoe, players, 10, np.random.default_rng(4), opening_plies=1)
    (r,) = results
    score = (r.wins + r.draws / 2 + 0.5) / (r.games + 1)  # one virtual draw
    assert expected_score(elo.rating("r1"), elo.rating("fixed")) == pytest.approx(score)


def test_parse_player_specs(tictactoe):
    assert isinstance(parse_player("random", tictactoe, default_simulations=5), RandomPlayer)
    mcts = parse_player("mcts:7", tictactoe, default_simulations=5)
    assert isinstance(mcts, SearchPlayer) and mcts.num_simulations == 7 and mcts.name == "mcts:7"
    assert parse_player("mcts", tictactoe, default_simulations=5).num_simulations == 5


def test_player_simulations_reads_each_specs_own_count():
    assert player_simulations("mcts:7", 5) == 7 and player_simulations("mcts", 5) == 5
    assert player_simulations("run/ckpt_000100.pt:800", 5) == 800
    assert player_simulations("run/ckpt_000100.pt", 5) == 5
    assert player_simulations("random", 5) is None and player_simulations("minimax", 5) is None


def test_arena_gives_each_player_leaves_from_its_own_simulations(monkeypatch):
    """``arena a:64 b:800 --sims 16``: each player batches leaves for its own search (2 and
    16), not all of them for --sims' 16 (one batched round for a 16-simulation search)."""
    import argparse

    import selfplay.arena.matches as matches
    from selfplay.verbs import run_arena

    seen = {}

    def fake_round_robin(game, players, *args, **kwargs):
        seen.update({p.name: p.search_kwargs["leaves_per_step"] for p in players})
        raise SystemExit(0)

    monkeypatch.setattr(matches, "round_robin", fake_round_robin)
    args = argparse.Namespace(game="tictactoe", players=["mcts:64", "mcts:800", "mcts"], sims=16,
                              leaves_per_step=None, device="cpu", search="puct", seed=0, games=2,
                              opening_plies=0, json=True)
    with pytest.raises(SystemExit):
        run_arena(args)
    assert seen == {"mcts:64": 2, "mcts:800": 16, "mcts": 1}
    args.leaves_per_step = 4  # asked for: every player
    with pytest.raises(SystemExit):
        run_arena(args)
    assert seen == {"mcts:64": 4, "mcts:800": 4, "mcts": 4}


@pytest.mark.parametrize("spec, match", [
    ("mcts:0", r"player 'mcts:0': simulations must be a positive integer, got '0'"),
    ("mcts:-3", r"simulations must be a positive integer"),
    ("mcts:many", r"simulations must be a positive integer, got 'many'"),
    ("randm", r"expected 'random', 'minimax', 'mcts:SIMS' or a checkpoint path\[:SIMS\]; "
              r"no file 'randm'"),
    ("mcts-fast", r"no file 'mcts-fast'"),  # not mcts with the default simulations
    ("runs/nowhere/ckpt_000100.pt", r"no file 'runs/nowhere/ckpt_000100.pt'"),
    ("runs/nowhere/ckpt_000100.pt:50", r"no file 'runs/nowhere/ckpt_000100.pt'"),
])
def test_parse_player_errors(tictactoe, spec, match):
    with pytest.raises(ValueError, match=match) as error:
        parse_player(spec, tictactoe, default_simulations=5)
    assert "\n" not in str(error.value)


def test_minimax_is_for_tictactoe_only():
    with pytest.raises(ValueError, match="tictactoe only"):
        parse_player("minimax", games.make("connect4"), default_simulations=5)


def test_parse_player_refuses_a_file_that_is_not_a_checkpoint(tictactoe, tmp_path):
    path = tmp_path / "notes.pt"
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a torch file"):
        parse_player(f"{path}:4", tictactoe, default_simulations=5)


def _tiny_checkpoint(game, path):
    from selfplay.checkpoint import save_checkpoint
    from selfplay.config import NetworkConfig, TrainConfig
    from selfplay.model_io import build_network, network_spec

    config = TrainConfig(network=NetworkConfig(blocks=1, channels=8, hidden=16))
    net = build_network(game, config, seed=0)
    return save_checkpoint(path, model_state=net.state_dict(), config={}, game=game.name,
                           game_options={}, step=0, network_version=0,
                           network_spec=network_spec(net))


def test_checkpoint_specs_with_and_without_simulations(tictactoe, tmp_path, monkeypatch):
    from networks.evaluator import ObservationEvaluator

    monkeypatch.chdir(tmp_path)
    _tiny_checkpoint(tictactoe, tmp_path / "run" / "ckpt_000000.pt")
    player = parse_player("run/ckpt_000000.pt:3", tictactoe, default_simulations=5)
    # the network (torch, or OpenVINO where installed) behind the evaluation cache
    assert isinstance(player.evaluator.inner, ObservationEvaluator)
    assert player.num_simulations == 3
    assert parse_player("run/ckpt_000000.pt", tictactoe, default_simulations=5).num_simulations == 5
    with pytest.raises(ValueError, match="simulations must be a positive integer"):
        parse_player("run/ckpt_000000.pt:0", tictactoe, default_simulations=5)


def test_checkpoint_in_a_folder_named_mcts_is_a_checkpoint(tictactoe, tmp_path, monkeypatch):
    """A relative checkpoint path that starts with "mcts" is not pure MCTS with rollouts."""
    from networks.evaluator import ObservationEvaluator

    monkeypatch.chdir(tmp_path)
    _tiny_checkpoint(tictactoe, tmp_path / "mcts_runs" / "ckpt_000000.pt")
    player = parse_player("mcts_runs/ckpt_000000.pt", tictactoe, default_simulations=5)
    assert isinstance(player.evaluator.inner, ObservationEvaluator)


def test_checkpoint_for_another_game_is_refused(tictactoe, tmp_path):
    path = _tiny_checkpoint(games.make("connect4"), tmp_path / "c4.pt")
    with pytest.raises(ValueError, match="is for game 'connect4', not 'tictactoe'"):
        parse_player(str(path), tictactoe, default_simulations=5)
