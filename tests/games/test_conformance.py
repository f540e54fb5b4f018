"""The conformance suite every Game passes: States, pools, rollouts and symmetries.

Any Game can be added to GAMES; other test modules (the adapters') call
``check_game_conformance(game, num_playouts, seed)``, which runs every check below.

Single-player games (``num_players == 1``, the Gymnasium adapter's) differ in two checked ways:
``returns()`` is the undiscounted sum of ``rewards()`` so far rather than zeros before the end,
and a pool's reward is the step's reward on every step, the last included.
"""

from __future__ import annotations

import numpy as np
import pytest

import games
from games import TERMINAL, EpisodicGame, Game, State, StatePool, Symmetry

GAMES = {
    "tictactoe": dict(name="tictactoe"),
    "connect4": dict(name="connect4"),
    "gomoku(size=5,k=4)": dict(name="gomoku", size=5, k=4),
    "othello": dict(name="othello"),
}
PLAYOUTS = {"tictactoe": 60, "connect4": 30, "gomoku(size=5,k=4)": 20, "othello": 8}


def check_game_conformance(game: Game, num_playouts: int, seed: int, *,
                           rollout_options: dict | None = None) -> None:
    """Runs every check of this suite on ``game``; raises AssertionError on the first failure.

    ``rollout_options`` go to check_rollouts (``num_rollouts``, ``solve_budget``): fewer for a
    game whose pool steps slowly.
    """
    check_static_facts(game)
    check_random_playouts(game, num_playouts, seed)
    check_pool_matches_states(game, num_playouts, seed)
    check_pool_copy(game, seed)
    check_rollouts(game, seed, **(rollout_options or {}))
    check_symmetries(game, num_playouts, seed)


# --- helpers -----------------------------------------------------------------------------------

def random_playout(game: Game, rng: np.random.Generator, max_steps: int | None = None
                   ) -> list[State]:
    """The states of one uniformly random game (initial to final, or ``max_steps`` actions)."""
    state = game.new_initial_state()
    states = [state.clone()]
    while not state.is_terminal() and (max_steps is None or len(states) <= max_steps):
        state.apply_action(int(rng.choice(state.legal_actions())))
        states.append(state.clone())
    return states


def viewpoint(state: State) -> int:
    """The player whose observation a pool returns: the player to move, 0 once over."""
    player = state.current_player()
    return 0 if player == TERMINAL else player


def assert_same_state(a: State, b: State, num_players: int) -> None:
    assert a.history() == b.history()
    assert a.current_player() == b.current_player()
    assert a.is_terminal() == b.is_terminal()
    np.testing.assert_array_equal(a.legal_actions_mask(), b.legal_actions_mask())
    np.testing.assert_array_equal(a.returns(), b.returns())
    for player in range(num_players):
        np.testing.assert_array_equal(a.observation(player), b.observation(player))


# --- checks ------------------------------------------------------------------------------------

def check_static_facts(game: Game) -> None:
    assert isinstance(game, Game)
    assert isinstance(game.name, str) and game.name
    assert game.num_actions >= 1 and game.num_players >= 1 and game.max_game_length >= 1
    assert isinstance(game.observation_shape, tuple)
    assert 0.0 < game.discount <= 1.0
    assert isinstance(game.symmetries, tuple)
    for symmetry in game.symmetries:
        assert isinstance(symmetry, Symmetry)
        np.testing.assert_array_equal(np.sort(symmetry.action_permutation),
                                      np.arange(game.num_actions))
    assert isinstance(game.new_initial_state(), State)
    assert isinstance(game.new_pool(2), StatePool)
    check_declared_protocols(game)


def check_declared_protocols(game: Game) -> None:
    """The facts callers read rather than probe for are declared by every game and state."""
    for name in ("frame_stack", "observation_storage", "seeded_episodes", "check_cloneable"):
        assert hasattr(game, name), f"{type(game).__name__} does not declare {name}"
    assert isinstance(game.frame_stack, int) and game.frame_stack >= 1
    if game.frame_stack > 1:
        assert game.observation_shape[0] == game.frame_stack
    assert np.dtype(game.observation_storage) in (np.float32, np.uint8)
    assert isinstance(game.seeded_episodes, bool)
    assert isinstance(game, EpisodicGame) or not game.seeded_episodes
    if game.seeded_episodes:
        seed = game.episode_seed(1)
        assert isinstance(seed, int) and seed == game.episode_seed(1) != game.episode_seed(2)
        assert game.new_initial_state(seed=seed).history() == []
    assert game.check_cloneable() is None
    state = game.new_initial_state()
    assert hasattr(state, "truncated"), f"{type(state).__name__} does not declare truncated"
    assert state.truncated is False


def check_random_playouts(game: Game, num_playouts: int, seed: int) -> None:
    """Masks agree with apply_action, the terminal sentinel, returns, clones, observations and
    history, over random games."""
    rng = np.random.default_rng(seed)
    num_actions, num_players = game.num_actions, game.num_players
    for _ in range(num_playouts):
        state = game.new_initial_state()
        actions = []
        total = 0.0  # single-player games: the sum of rewards() so far
        while not state.is_terminal():
            player = state.current_player()
            assert 0 <= player < num_players
            mask = state.legal_actions_mask()
            assert mask.dtype == np.bool_ and mask.shape == (num_actions,) and mask.any()
            assert state.legal_actions() == np.flatnonzero(mask).tolist()
            if num_players == 1:
                assert state.returns()[0] == pytest.approx(total)
            else:
                np.testing.assert_array_equal(state.returns(), np.zeros(num_players))
            observation = state.observation(player)
            assert observation.shape == game.observation_shape
            assert observation.dtype == np.float32 and np.isfinite(observation).all()
            assert state.history() == actions
            assert state.truncated is False  # only an ended episode may have been cut
            # Illegal actions raise and change nothing: out of range, and a few unmasked ones.
            illegal = np.flatnonzero(~mask)
            for action in [-1, num_actions] + rng.permutation(illegal)[:3].tolist():
                with pytest.raises(ValueError):
                    state.apply_action(action)
            assert state.history() == actions
            np.testing.assert_array_equal(state.legal_actions_mask(), mask)
            # A clone is independent of the original, both ways.
            before = state.clone()
            action = int(rng.choice(np.flatnonzero(mask)))
            state.apply_action(action)
            actions.append(action)
            total += float(state.rewards()[0])
            assert before.history() == actions[:-1]
            np.testing.assert_array_equal(before.legal_actions_mask(), mask)
            np.testing.assert_array_equal(before.observation(player), observation)
            before.apply_action(action)
            assert_same_state(before, state, num_players)
            assert len(actions) <= game.max_game_length
        assert state.current_player() == TERMINAL
        assert not state.legal_actions_mask().any() and state.legal_actions() == []
        for action in (0, num_actions - 1):
            with pytest.raises(ValueError):
                state.apply_action(action)
        returns = state.returns()
        assert returns.dtype == np.float64 and returns.shape == (num_players,)
        if game.zero_sum:  # board games: win, draw or loss
            assert np.all(np.abs(returns) <= 1.0) and returns.sum() == pytest.approx(0.0)
        if num_players == 1:
            assert returns[0] == pytest.approx(total)
        assert state.rewards().shape == (num_players,)
        assert isinstance(state.truncated, bool)
        assert isinstance(str(state), str) and str(state)
        # The rules are deterministic: replaying the history gives the same game.
        assert_same_state(game.state_from_actions(actions), state, num_players)
    with pytest.raises(ValueError):
        game.state_from_actions([-1])


def check_pool_matches_states(game: Game, num_playouts: int, seed: int) -> None:
    """Random games stepped in a pool, in batch and in scattered slots, and through State
    objects give the same players, masks, observations, rewards and states."""
    rng = np.random.default_rng(seed)
    capacity = 2 * num_playouts + 3
    pool = game.new_pool(capacity)
    slots = rng.permutation(capacity)[:num_playouts].astype(np.int64)
    states = [game.new_initial_state() for _ in range(num_playouts)]
    for slot, state in zip(slots, states):
        pool.set_state(int(slot), state)
    live = np.arange(num_playouts)
    while len(live):
        live_slots = slots[live]
        np.testing.assert_array_equal(pool.current_player(live_slots),
                                      [states[i].current_player() for i in live])
        np.testing.assert_array_equal(pool.legal_mask(live_slots),
                                      np.stack([states[i].legal_actions_mask() for i in live]))
        observations = pool.observations(live_slots)
        assert observations.dtype == np.float32
        np.testing.assert_array_equal(
            observations, np.stack([states[i].observation(viewpoint(states[i])) for i in live]))
        actions = np.array([rng.choice(states[i].legal_actions()) for i in live], dtype=np.int64)
        movers = [states[i].current_player() for i in live]
        reward, terminal = pool.apply(live_slots, actions)
        assert reward.shape == terminal.shape == (len(live),) and terminal.dtype == np.bool_
        for k, i in enumerate(live):
            state = states[i]
            state.apply_action(int(actions[k]))
            assert terminal[k] == state.is_terminal()
            # Two-player games: the mover's final return on the last move. Single-player
            # games: the step's reward on every move (returns() is the whole episode's).
            last_move = state.is_terminal() and game.num_players > 1
            expected = state.returns() if last_move else state.rewards()
            assert reward[k] == pytest.approx(expected[movers[k]])
            assert_same_state(pool.get_state(int(slots[i])), state, game.num_players)
        live = live[~terminal]
    assert (pool.current_player(slots) == TERMINAL).all()
    assert not pool.legal_mask(slots).any()
    empty = np.zeros(0, dtype=np.int64)
    assert pool.legal_mask(empty).shape == (0, game.num_actions)
    assert pool.observations(empty).shape == (0, *game.observation_shape)


def check_pool_copy(game: Game, seed: int) -> None:
    """copy makes independent slots; get_state and set_state copy too."""
    rng = np.random.default_rng(seed)
    state = random_playout(game, rng, max_steps=3)[-1]
    pool = game.new_pool(4)
    pool.set_state(0, state)
    pool.copy(np.array([0, 0], dtype=np.int64), np.array([1, 3], dtype=np.int64))
    for slot in (1, 3):
        assert_same_state(pool.get_state(slot), state, game.num_players)
    if not state.is_terminal():
        action = state.legal_actions()[0]
        pool.apply(np.array([1], dtype=np.int64), np.array([action], dtype=np.int64))
        assert pool.get_state(1).history() == state.history() + [action]
        for slot in (0, 3):
            assert_same_state(pool.get_state(slot), state, game.num_players)
    # The pool holds copies: changing the State, or a state got from the pool, changes no slot.
    history = state.history()
    for changed in (state, pool.get_state(0)):
        if not changed.is_terminal():
            changed.apply_action(changed.legal_actions()[0])
    assert pool.get_state(0).history() == history


def _random_play_value(state: State, budget: list[int]) -> float:
    """The exact expected outcome of uniformly random play from ``state``, for its player to
    move; spends ``budget[0]`` nodes and raises OverflowError when it runs out."""
    budget[0] -= 1
    if budget[0] < 0:
        raise OverflowError
    player = state.current_player()
    total = 0.0
    actions = state.legal_actions()
    for action in actions:
        child = state.clone()
        child.apply_action(action)
        if child.is_terminal():
            total += child.returns()[player]
        else:
            sign = 1.0 if child.current_player() == player else -1.0
            total += sign * _random_play_value(child, budget)
    return total / len(actions)


def check_rollouts(game: Game, seed: int, num_rollouts: int = 3000, solve_budget: int = 500
                   ) -> None:
    """Rollouts: the same seed gives the same outcomes, slots stay unchanged, a finished game
    gives 0, and near the end of a game the mean outcome matches the exact value of random play
    (which checks both the uniform choice and the point of view); the last two for two-player
    zero-sum games only."""
    bounded = game.zero_sum and game.num_players == 2
    rng = np.random.default_rng(seed)
    finished = random_playout(game, rng)[-1]
    near_end = []  # (state, exact value): per playout, the earliest of its last states that fits
    for _ in range(30 if bounded else 0):
        found = None
        for state in reversed(random_playout(game, rng)[-6:-1]):
            try:
                found = (state, _random_play_value(state, [solve_budget]))
            except OverflowError:
                break
        if found:
            near_end.append(found)
        if len(near_end) == 3:
            break
    assert near_end or not bounded, "no position near the end of a game was small enough to solve"
    pool = game.new_pool(len(near_end) + 2)
    pool.set_state(0, game.new_initial_state())
    pool.set_state(1, finished)
    for k, (state, _) in enumerate(near_end):
        pool.set_state(k + 2, state)
    slots = np.arange(len(near_end) + 2, dtype=np.int64)
    before = [pool.get_state(int(s)) for s in slots]
    first = pool.rollout(slots, np.random.default_rng(seed))
    np.testing.assert_array_equal(first, pool.rollout(slots, np.random.default_rng(seed)))
    assert first.dtype == np.float64 and first.shape == (len(slots),)
    assert first[1] == 0.0
    assert np.all(np.abs(first) <= 1.0) or not bounded
    for slot, state in zip(slots, before):
        assert_same_state(pool.get_state(int(slot)), state, game.num_players)
    # Many rollouts of the same slot in one call are independent draws.
    for k, (state, value) in enumerate(near_end):
        outcomes = pool.rollout(np.full(num_rollouts, k + 2, dtype=np.int64), rng)
        assert np.all(np.abs(outcomes) <= 1.0)
        tolerance = 4.5 * max(outcomes.std(), 0.05) / np.sqrt(num_rollouts)
        assert abs(outcomes.mean() - value) < tolerance, (state.history(), value)


def check_symmetries(game: Game, num_playouts: int, seed: int) -> None:
    """Each symmetry maps observations and masks of a position to those of the transformed
    position: played out move by move wherever the initial position is symmetric under it."""
    rng = np.random.default_rng(seed)
    initial = game.new_initial_state()
    playouts = [random_playout(game, rng) for _ in range(max(1, num_playouts // 4))]
    for symmetry in game.symmetries:
        inverse = np.argsort(symmetry.action_permutation)  # old action -> new action
        observation = initial.observation(0)
        image = symmetry.transform_observation(observation)
        assert image.shape == observation.shape and image.dtype == observation.dtype
        # Batched: the transform acts on the trailing observation_shape axes.
        batched = symmetry.transform_observation(np.stack([observation, observation]))
        np.testing.assert_array_equal(batched[1], image)
        if not np.array_equal(image, observation):
            continue  # the transformed game does not start from the initial position
        for states in playouts:
            history = states[-1].history()
            image_state = game.state_from_actions([int(inverse[a]) for a in history])
            np.testing.assert_array_equal(image_state.returns(), states[-1].returns())
            image_state = game.new_initial_state()
            for state, action in zip(states, history + [None]):
                np.testing.assert_array_equal(
                    image_state.legal_actions_mask(),
                    symmetry.transform_policy(state.legal_actions_mask()))
                for player in range(game.num_players):
                    np.testing.assert_array_equal(
                        image_state.observation(player),
                        symmetry.transform_observation(state.observation(player)))
                if action is not None:
                    image_state.apply_action(int(inverse[action]))


# --- the native games --------------------------------------------------------------------------

@pytest.fixture(scope="module", params=list(GAMES))
def case(request):
    options = dict(GAMES[request.param])
    return games.make(options.pop("name"), **options), PLAYOUTS[request.param]


def test_static_facts(case):
    check_static_facts(case[0])


def test_random_playouts(case):
    game, playouts = case
    check_random_playouts(game, playouts, seed=1)


def test_pool_matches_states(case):
    game, playouts = case
    check_pool_matches_states(game, playouts, seed=2)


def test_pool_copy(case):
    check_pool_copy(case[0], seed=3)


def test_rollouts(case):
    check_rollouts(case[0], seed=4)


def test_symmetries(case):
    game, playouts = case
    check_symmetries(game, playouts, seed=5)


def test_check_game_conformance_runs_every_check():
    check_game_conformance(games.make("tictactoe"), num_playouts=4, seed=6)
