"""The PettingZoo adapters, both ways: PettingZooGame (PettingZoo classic env -> Game) and
to_pettingzoo (Game -> PettingZoo AEC env)."""

from __future__ import annotations

import copy
import functools
import importlib
import warnings

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
pytest.importorskip("pygame")  # PettingZoo's classic envs import it at module level

from pettingzoo.test import api_test  # noqa: E402
from pettingzoo.utils import wrappers  # noqa: E402

from games.adapters import SUPPORTED, PettingZooGame, to_pettingzoo  # noqa: E402
from games.base import TERMINAL  # noqa: E402

NATIVE_GAMES = ("tictactoe", "connect4", "gomoku", "othello")

# (env name, constructor kwargs) for every supported env; go on a small board.
ENVS = {
    "tictactoe_v3": {},
    "connect_four_v3": {},
    "go_v6": {"board_size": 5},
    "chess_v6": {},
}

_GAMES: dict[tuple, PettingZooGame] = {}


def pz_game(name: str, clone: str = "copy", **kwargs) -> PettingZooGame:
    """Games are cached: building one makes an env, and chess's is slow to build."""
    kwargs = kwargs or ENVS[name]
    key = (name, clone, tuple(sorted(kwargs.items())))
    if key not in _GAMES:
        if name == "chess_v6":
            pytest.importorskip("chess")
        _GAMES[key] = PettingZooGame(name, clone=clone, **kwargs)
    return _GAMES[key]


def random_moves(state, count: int, rng: np.random.Generator):
    for _ in range(count):
        if state.is_terminal():
            break
        legal = state.legal_actions()
        state.apply_action(int(legal[rng.integers(len(legal))]))
    return state


def snapshot(state, num_players: int) -> dict:
    """Everything observable about a state, copied."""
    return {
        "player": state.current_player(),
        "mask": state.legal_actions_mask().copy(),
        "history": list(state.history()),
        "text": str(state),
        "returns": state.returns().copy(),
        "obs": [state.observation(p).copy() for p in range(num_players)],
    }


def assert_same(a: dict, b: dict) -> None:
    assert a["player"] == b["player"]
    assert a["history"] == b["history"]
    assert a["text"] == b["text"]
    np.testing.assert_array_equal(a["mask"], b["mask"])
    np.testing.assert_array_equal(a["returns"], b["returns"])
    for obs_a, obs_b in zip(a["obs"], b["obs"]):
        np.testing.assert_array_equal(obs_a, obs_b)


# ------------------------------------------------------------------------------ names and facts


def test_supported_names():
    assert SUPPORTED == tuple(ENVS)


@pytest.mark.parametrize("name", ["no_such_env_v0", "hanabi_v5", "leduc_holdem_v4", "rps_v2",
                                  "go_v5", "connect_four"])
def test_unknown_or_unsupported_env_raises_listing_supported(name):
    with pytest.raises(ValueError) as error:
        PettingZooGame(name)
    message = str(error.value)
    assert name in message
    assert all(supported in message for supported in SUPPORTED)


def test_a_pettingzoo_release_without_the_env_version_is_one_line_and_games_lists_on(
        monkeypatch, capsys):
    """PettingZoo 1.27 has go_v5 where 1.28 has go_v6: the adapter says so on one line, and
    `zeroplay games` reports that env on its row and lists the others."""
    import pettingzoo
    from pettingzoo.env_registry.exceptions import VersionNotFound

    from selfplay.cli import main

    real_spec = pettingzoo.spec

    def spec_of_1_27(kind, registry_id):
        if registry_id == "classic/go-v6":
            raise VersionNotFound("Environment version v6 for 'classic/go' not found. "
                                  "Available version: v5")
        return real_spec(kind, registry_id)

    monkeypatch.setattr(pettingzoo, "spec", spec_of_1_27)
    with pytest.raises(ValueError) as error:
        PettingZooGame("go_v6")
    assert "\n" not in str(error.value)
    assert "classic/go-v6" in str(error.value) and "v5" in str(error.value)
    assert "pettingzoo>=1.28" in str(error.value)
    assert main(["games"]) == 0
    rows = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()[1:]}
    assert "ValueError" in rows["pettingzoo:go_v6"] and "v5" in rows["pettingzoo:go_v6"]
    assert rows["pettingzoo:connect_four_v3"].split()[1:3] == ["7", "2"]
    assert rows["connect4"].split()[1:3] == ["7", "2"]


def test_bad_arguments_raise_value_error():
    with pytest.raises(ValueError, match="clone"):
        PettingZooGame("tictactoe_v3", clone="pickle")
    with pytest.raises(ValueError, match="render_mode"):
        PettingZooGame("tictactoe_v3", render_mode="human")
    with pytest.raises(ValueError, match="bad arguments"):
        PettingZooGame("tictactoe_v3", board_size=5)


def test_registry_makes_pettingzoo_games_by_name():
    from games import registry

    assert all(f"pettingzoo:{name}" in registry.available() for name in SUPPORTED)
    game = registry.make("pettingzoo:go_v6", board_size=5)
    assert game == pz_game("go_v6") == pz_game("go_v6", "replay")
    assert game != pz_game("go_v6", board_size=7) and game != pz_game("tictactoe_v3")
    assert hash(game) == hash(pz_game("go_v6"))
    assert game.name == "pettingzoo:go_v6" and game._options() == {"board_size": 5}
    assert repr(game) == "PettingZooGame('go_v6', board_size=5)"


@pytest.mark.parametrize("name, num_actions, shape, max_length", [
    ("tictactoe_v3", 9, (2, 3, 3), 9),
    ("connect_four_v3", 7, (2, 6, 7), 42),
    ("go_v6", 26, (17, 5, 5), 100),
    ("chess_v6", 4672, (111, 8, 8), 11898),
])
def test_static_facts(name, num_actions, shape, max_length):
    game = pz_game(name)
    assert game.num_actions == num_actions
    assert game.num_players == 2
    assert game.observation_shape == shape
    assert game.max_game_length == max_length
    assert game.zero_sum and game.symmetries == () and game.discount == 1.0
    state = game.new_initial_state()
    assert state.current_player() == 0
    for player in range(2):
        observation = state.observation(player)
        assert observation.dtype == np.float32 and observation.shape == shape


def test_observation_is_channels_first_of_the_env_planes():
    game = pz_game("connect_four_v3")
    state = game.state_from_actions([3, 3, 4])
    # Player 0 has stones at the bottom of columns 3 and 4, player 1 one on top of column 3.
    mine, theirs = state.observation(0)
    assert mine[5, 3] == mine[5, 4] == 1 and mine.sum() == 2
    assert theirs[4, 3] == 1 and theirs.sum() == 1
    np.testing.assert_array_equal(state.observation(1)[0], theirs)
    raw = state._env.observe("player_0")["observation"]
    np.testing.assert_array_equal(state.observation(0), np.moveaxis(raw, -1, 0))


# --------------------------------------------------------------------------------------- cloning


@pytest.mark.parametrize("name", ["connect_four_v3", "go_v6", "chess_v6"])
def test_deepcopy_of_a_pettingzoo_env_loses_the_game(name):
    """Why clone cannot use copy.deepcopy: EzPickle envs are rebuilt from their constructor
    arguments, so the copy has no position (not even agent_selection)."""
    state = random_moves(pz_game(name).new_initial_state(), 4, np.random.default_rng(0))
    copied = copy.deepcopy(state._env)
    if getattr(copied, "agent_selection", None) is not None:
        pytest.skip("deepcopy keeps the position in this PettingZoo version")
    assert not hasattr(copied, "_cumulative_rewards")  # a fresh env, not even reset
    assert hasattr(state._env, "_cumulative_rewards")


@pytest.mark.parametrize("name", list(ENVS))
def test_clone_keeps_the_board_and_is_independent(name):
    game = pz_game(name)
    rng = np.random.default_rng(1)
    original = random_moves(game.new_initial_state(), 6, rng)
    before = snapshot(original, 2)
    clone = original.clone()
    assert_same(snapshot(clone, 2), before)
    # Same position as a fresh env that replays the moves.
    assert_same(snapshot(pz_game(name, "replay").state_from_actions(before["history"]), 2),
                before)

    # Playing on the clone leaves the original unchanged ...
    random_moves(clone, 3, rng)
    assert len(clone.history()) == len(before["history"]) + 3
    assert_same(snapshot(original, 2), before)
    # ... and playing on the original leaves the clone unchanged.
    clone_before = snapshot(clone, 2)
    random_moves(original, 2, rng)
    assert_same(snapshot(clone, 2), clone_before)
    # Each still plays on as a fresh replay of its own moves would.
    for state in (original, clone):
        assert_same(snapshot(state, 2),
                    snapshot(pz_game(name, "replay").state_from_actions(state.history()), 2))


@pytest.mark.parametrize("name", ["tictactoe_v3", "connect_four_v3", "go_v6"])
def test_copy_and_replay_clones_agree_over_whole_games(name):
    copy_game, replay_game = pz_game(name), pz_game(name, "replay")
    rng = np.random.default_rng(2)
    for _ in range(2):
        by_copy, by_replay = copy_game.new_initial_state(), replay_game.new_initial_state()
        while not by_copy.is_terminal():
            legal = by_copy.legal_actions()
            action = int(legal[rng.integers(len(legal))])
            by_copy = by_copy.clone()
            by_copy.apply_action(action)
            by_replay = by_replay.clone()
            by_replay.apply_action(action)
            assert_same(snapshot(by_copy, 2), snapshot(by_replay, 2))
        assert by_replay.is_terminal()


def test_go_boards_of_different_sizes_do_not_interfere():
    """go_base keeps the board size in module globals, set by every go env constructor."""
    small, large = pz_game("go_v6", board_size=5), pz_game("go_v6", board_size=7)
    rng = np.random.default_rng(3)
    s, l = small.new_initial_state(), large.new_initial_state()
    for _ in range(10):
        random_moves(s, 1, rng)
        random_moves(l, 1, rng)
    PettingZooGame("go_v6", board_size=9)  # a constructor resets the globals again
    random_moves(s, 5, rng)
    random_moves(l, 5, rng)
    assert s.legal_actions_mask().shape == (26,) and l.legal_actions_mask().shape == (50,)
    for game, state in ((small, s), (large, l)):
        assert_same(snapshot(state, 2),
                    snapshot(PettingZooGame("go_v6", clone="replay", board_size=game._env_kwargs[
                        "board_size"]).state_from_actions(state.history()), 2))


# -------------------------------------------------------------------------------- play and ends


def test_illegal_and_late_actions_raise_value_error():
    game = pz_game("tictactoe_v3")
    state = game.state_from_actions([4])
    with pytest.raises(ValueError, match="illegal"):
        state.apply_action(4)
    with pytest.raises(ValueError, match="0..8"):
        state.apply_action(9)
    with pytest.raises(ValueError, match="move 2"):
        game.state_from_actions([0, 0])
    # X wins down the left column (squares 0, 1, 2 are column 0).
    won = game.state_from_actions([0, 3, 1, 4, 2])
    assert won.is_terminal() and won.current_player() == TERMINAL
    np.testing.assert_array_equal(won.returns(), [1.0, -1.0])
    np.testing.assert_array_equal(won.rewards(), [1.0, -1.0])
    assert not won.legal_actions_mask().any() and won.legal_actions() == []
    with pytest.raises(ValueError, match="over"):
        won.apply_action(5)
    assert str(won).splitlines()[0] == "X O ."


@pytest.mark.parametrize("name", ["tictactoe_v3", "connect_four_v3", "go_v6"])
def test_random_games_end_with_zero_sum_returns(name):
    game = pz_game(name)
    rng = np.random.default_rng(4)
    for _ in range(3):
        state = game.new_initial_state()
        while not state.is_terminal():
            assert state.current_player() in (0, 1)
            np.testing.assert_array_equal(state.returns(), [0.0, 0.0])
            random_moves(state, 1, rng)
        assert len(state.history()) <= game.max_game_length
        returns = state.returns()
        assert returns.sum() == 0 and returns[0] in (-1.0, 0.0, 1.0)


def test_go_ends_at_the_move_cap_scored_by_area():
    game = pz_game("go_v6", board_size=3)
    rng = np.random.default_rng(5)
    state = game.new_initial_state()
    passing = game.num_actions - 1
    while not state.is_terminal():  # never pass unless forced: no two passes in a row
        legal = [a for a in state.legal_actions() if a != passing] or [passing]
        state.apply_action(int(legal[rng.integers(len(legal))]))
    assert len(state.history()) == game.max_game_length == 36
    assert state.returns().sum() == 0 and state.returns()[0] in (-1.0, 0.0, 1.0)
    assert state.clone().is_terminal()


# ---------------------------------------------------------------------------------- the pool


def test_object_pool_over_a_pettingzoo_game_is_consistent():
    game = pz_game("tictactoe_v3")
    root = game.state_from_actions([0, 4, 8])
    pool = game.new_pool(12)
    pool.set_state(0, root)
    children = np.array(root.legal_actions())  # 6 moves for O
    slots = np.arange(1, 1 + len(children))
    pool.copy(np.zeros(len(slots), dtype=np.int64), slots)
    reward, terminal = pool.apply(slots, children)
    assert not terminal.any() and not reward.any()
    for slot, action in zip(slots.tolist(), children.tolist()):
        expected = game.state_from_actions([0, 4, 8, action])
        assert_same(snapshot(pool.get_state(slot), 2), snapshot(expected, 2))
    np.testing.assert_array_equal(pool.current_player(slots), np.zeros(len(slots)))
    np.testing.assert_array_equal(
        pool.legal_mask(slots), [game.state_from_actions([0, 4, 8, int(a)]).legal_actions_mask()
                                 for a in children])
    assert pool.observations(slots).shape == (len(slots), 2, 3, 3)
    # The root is untouched by its children.
    assert_same(snapshot(pool.get_state(0), 2), snapshot(root, 2))

    # Rollouts: same seed, same values; slots unchanged; values in [-1, 1].
    before = [snapshot(pool.get_state(s), 2) for s in slots.tolist()]
    first = pool.rollout(slots, np.random.default_rng(6))
    second = pool.rollout(slots, np.random.default_rng(6))
    np.testing.assert_array_equal(first, second)
    assert set(first.tolist()) <= {-1.0, 0.0, 1.0}
    for slot, snap in zip(slots.tolist(), before):
        assert_same(snapshot(pool.get_state(slot), 2), snap)

    # A move that wins reports the mover's return; a won slot rolls out to 0.
    pool.set_state(10, game.state_from_actions([0, 3, 1, 4]))  # X to move, 2 wins
    reward, terminal = pool.apply(np.array([10]), np.array([2]))
    assert terminal[0] and reward[0] == 1.0
    assert pool.current_player(np.array([10]))[0] == TERMINAL
    assert pool.rollout(np.array([10]), np.random.default_rng(0))[0] == 0.0
    # A position with one move left rolls out to its known result, for the player to move.
    pool.set_state(11, game.state_from_actions([0, 4, 1, 2, 6, 3, 5, 7]))  # X to move at 8
    assert pool.rollout(np.array([11]), np.random.default_rng(0))[0] == 0.0


# ------------------------------------------------------------------------- conformance suite


def _conformance_module():
    return importlib.import_module("tests.games.test_conformance")


# PettingZoo's go steps in ~0.25 ms, and the suite's rollout check (3 x 3000 random games, exact
# random-play values solved with up to 500 nodes per try) takes ~35 s on it. Fewer rollouts keep
# the same 4.5-sigma test with a wider tolerance; a smaller budget gives up sooner on positions
# whose random-play tree is too big (it still finds positions to solve for these seeds).
ROLLOUT_OPTIONS = {
    "tictactoe_v3": {},
    "connect_four_v3": {"num_rollouts": 500},
    "go_v6": {"num_rollouts": 300, "solve_budget": 150},
}


@pytest.mark.parametrize("name", list(ROLLOUT_OPTIONS))
def test_pettingzoo_game_passes_the_conformance_suite(name, monkeypatch):
    module = _conformance_module()
    if ROLLOUT_OPTIONS[name]:
        monkeypatch.setattr(module, "check_rollouts",
                            functools.partial(module.check_rollouts, **ROLLOUT_OPTIONS[name]))
    module.check_game_conformance(pz_game(name), num_playouts=3, seed=0)


# ------------------------------------------------------------------- Game -> PettingZoo AEC env


def _native_game(name: str):
    from games import registry

    assert name in registry.available()
    return registry.make(name)


def run_api_test(env, num_cycles: int) -> None:
    with warnings.catch_warnings():
        # api_test warns about all-zero observations of an empty board: expected.
        warnings.simplefilter("ignore", UserWarning)
        api_test(env, num_cycles=num_cycles)


@pytest.mark.parametrize("name", NATIVE_GAMES)
def test_api_test_on_native_games(name):
    run_api_test(to_pettingzoo(_native_game(name)), num_cycles=500)


@pytest.mark.parametrize("name", ["tictactoe_v3", "connect_four_v3", "go_v6"])
def test_api_test_on_pettingzoo_games_round_trip(name):
    run_api_test(to_pettingzoo(pz_game(name), render_mode="ansi"), num_cycles=200)


def test_api_test_with_pettingzoos_illegal_move_wrappers():
    env = to_pettingzoo(pz_game("connect_four_v3"))
    run_api_test(wrappers.OrderEnforcingWrapper(
        wrappers.TerminateIllegalWrapper(env, illegal_reward=-1)), num_cycles=200)


def test_aec_bookkeeping_over_a_won_game():
    env = to_pettingzoo(pz_game("tictactoe_v3"))
    env.reset(seed=0, options=None)
    assert env.agents == ["player_0", "player_1"] and env.agent_selection == "player_0"
    spaces = env.observation_space("player_0")
    assert spaces["observation"].dtype == np.float32
    assert spaces["action_mask"].dtype == np.int8
    assert env.action_space("player_1").n == 9
    assert env.metadata["is_parallelizable"] is False
    assert env.metadata["name"] == "pettingzoo:tictactoe_v3"

    with pytest.raises(ValueError, match="illegal"):
        env.step(9)
    for action in (0, 3, 1, 4):
        env.step(action)
    observation = env.observe("player_1")
    assert observation["action_mask"].dtype == np.int8 and not observation["action_mask"].any()
    assert observation["observation"].dtype == np.float32
    with pytest.raises(ValueError, match="illegal"):
        env.step(4)
    with pytest.raises(ValueError, match="None"):
        env.step(None)
    env.step(2)  # X completes column 0
    assert env.rewards == {"player_0": 1.0, "player_1": -1.0}
    assert all(env.terminations.values())
    assert env.agent_selection == "player_1"
    _, reward, terminated, truncated, _ = env.last()
    assert (reward, terminated, truncated) == (-1.0, True, False)
    env.step(None)
    assert env.agents == ["player_0"]
    _, reward, terminated, _, _ = env.last()
    assert (reward, terminated) == (1.0, True)
    env.step(None)
    assert env.agents == []


def test_render_modes(capsys):
    game = pz_game("tictactoe_v3")
    env = to_pettingzoo(game, render_mode="ansi")
    env.reset()
    env.step(4)
    assert env.render() == str(game.state_from_actions([4]))
    human = to_pettingzoo(game, render_mode="human")
    human.reset()
    capsys.readouterr()
    human.step(4)
    assert capsys.readouterr().out.strip() == str(game.state_from_actions([4])).strip()
    silent = to_pettingzoo(game)
    silent.reset()
    with pytest.warns(UserWarning, match="render mode"):
        assert silent.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        to_pettingzoo(game, render_mode="rgb_array")
    env.close()
