"""The Gymnasium adapter (gym:<id>, minatar:<game>, atari:<Game>): conformance, exact clones,
seeding, terminated vs truncated, Atari frames, and one-line errors for bad names."""

from __future__ import annotations

import functools
import pickle
import subprocess
import sys
import threading

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import games  # noqa: E402
from games import TERMINAL  # noqa: E402
from games.adapters.gymnasium import MINATAR_GAMES, GymnasiumGame, examples  # noqa: E402
from games.adapters.gymnasium.atari import _sticky_uniform  # noqa: E402

from .test_conformance import check_game_conformance  # noqa: E402


@functools.cache
def cached(name: str, **options) -> GymnasiumGame:
    """Games are cached: MinAtar's import takes a second, a seeded Atari reset 0.1 s."""
    return games.make(name, **options)


def needs(module: str) -> None:
    pytest.importorskip(module)


def record(state, actions) -> list:
    """Plays ``actions`` (stopping at the end) and returns what each step showed."""
    seen = []
    for action in actions:
        if state.is_terminal():
            break
        state.apply_action(int(action))
        seen.append((state.observation(0), float(state.rewards()[0]), state.terminated,
                     state.truncated))
    return seen


def assert_same_records(a: list, b: list) -> None:
    assert len(a) == len(b)
    for (obs_a, *rest_a), (obs_b, *rest_b) in zip(a, b):
        np.testing.assert_array_equal(obs_a, obs_b)
        assert rest_a == rest_b


def one_line_error(match: str, make, *args, **kwargs) -> str:
    with pytest.raises(ValueError, match=match) as info:
        make(*args, **kwargs)
    message = str(info.value)
    assert "\n" not in message, message
    return message


# ------------------------------------------------------------------------------- conformance


def test_conformance_cartpole():
    check_game_conformance(cached("gym:CartPole-v1"), num_playouts=6, seed=0)


def test_conformance_frozen_lake():  # a Discrete observation space (one-hot), RNG in step
    game = cached("gym:FrozenLake-v1")
    assert game.observation_shape == (16,)
    check_game_conformance(game, num_playouts=6, seed=1)


def test_conformance_minatar_breakout():
    needs("minatar")
    check_game_conformance(cached("minatar:breakout"), num_playouts=4, seed=2)


def test_conformance_atari_pong():
    needs("ale_py")
    check_game_conformance(cached("atari:Pong", max_episode_steps=6), num_playouts=2, seed=3)


# ---------------------------------------------------------------------------- static facts


def test_facts():
    cartpole = cached("gym:CartPole-v1")
    assert (cartpole.name, cartpole.num_actions, cartpole.num_players) == ("gym:CartPole-v1", 2, 1)
    assert cartpole.observation_shape == (4,) and cartpole.max_game_length == 500
    assert not cartpole.zero_sum and cartpole.symmetries == () and cartpole.discount == 0.997
    assert cartpole.frame_stack == 1 and cartpole.new_initial_state().frame() is None
    assert cached("gym:Acrobot-v1").num_actions == 3
    assert cached("gym:CartPole-v1", max_episode_steps=7, discount=0.99).max_game_length == 7
    assert "gym:CartPole-v1" in examples() and "gym:Acrobot-v1" in examples()


def test_minatar_games():
    needs("minatar")
    actions = {"asterix": 5, "breakout": 3, "freeway": 3, "seaquest": 6, "space_invaders": 4}
    for name in MINATAR_GAMES:
        game = cached(f"minatar:{name}")
        assert game.num_actions == actions[name] and game.max_game_length == 10_000
        state = game.new_initial_state()
        channels = state.observation(0).shape[0]
        assert game.observation_shape == (channels, 10, 10)
        clone = state.clone()
        assert_same_records(record(state, [0, 1, 2] * 5), record(clone, [0, 1, 2] * 5))
        assert str(state).count("\n") == 11  # a title, 10 rows, a legend
    assert cached("minatar:breakout", minimal_action_set=False).num_actions == 6


def test_atari_facts_and_frames():
    needs("ale_py")
    game = cached("atari:Pong")
    assert game.observation_shape == (4, 84, 84) and game.frame_stack == 4
    assert game.num_actions == 6 and game.max_game_length == 27_000
    state = game.new_initial_state()
    first = state.observation(0)
    assert first.dtype == np.float32 and 0.0 <= first.min() and first.max() <= 1.0
    np.testing.assert_array_equal(first[0], first[3])  # the first frame, repeated
    frames = [state.frame()]
    for action in [1, 2, 3, 2, 3]:
        before = state.observation(0)
        state.apply_action(action)
        frame = state.frame()
        assert frame.dtype == np.uint8 and frame.shape == (84, 84) and not frame.flags.writeable
        frames.append(frame)
        observation = state.observation(0)
        np.testing.assert_array_equal(observation[:-1], before[1:])  # the stack shifts by one
        np.testing.assert_array_equal(observation[-1], frame / np.float32(255.0))
    np.testing.assert_array_equal(game.frames_to_observation(np.stack(frames[-4:])),
                                  state.observation(0))
    assert len({f.tobytes() for f in frames}) > 1


# -------------------------------------------------------------------------------- cloning


@pytest.mark.parametrize("name, options, module", [
    ("gym:CartPole-v1", {}, None),
    ("gym:FrozenLake-v1", {}, None),
    ("minatar:breakout", {}, "minatar"),
    ("minatar:seaquest", {}, "minatar"),
    ("atari:Pong", {}, "ale_py"),
])
def test_clone_reproduces_the_same_future(name, options, module):
    if module:
        needs(module)
    game = cached(name, **options)
    rng = np.random.default_rng(7)
    state = game.new_initial_state(seed=5)
    warmup = rng.integers(game.num_actions, size=8).tolist()
    record(state, warmup)
    future = rng.integers(game.num_actions, size=40).tolist()
    clone = state.clone()
    other = state.clone()
    # Interleaved: original and clone step in turn (Atari: one emulator restored each time).
    interleaved_a, interleaved_b = [], []
    for action in future:
        interleaved_a += record(state, [action])
        interleaved_b += record(clone, [action])
    assert_same_records(interleaved_a, interleaved_b)
    # The third copy, played after both, and a fresh replay of the episode see the same future.
    assert_same_records(record(other, future), interleaved_a)
    replay = game.new_initial_state(seed=5)
    record(replay, warmup)
    assert_same_records(record(replay, future), interleaved_a)
    assert state.history() == clone.history() == (warmup + future)[:len(state.history())]
    game.check_cloneable()


class _GlobalStateEnv(gymnasium.Env):
    """Keeps its state in the class, so a copy shares it: clones are not independent."""

    observation_space = gymnasium.spaces.Box(-1e9, 1e9, (1,), np.float32)
    action_space = gymnasium.spaces.Discrete(2)
    counter = [0]

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        _GlobalStateEnv.counter[0] = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        _GlobalStateEnv.counter[0] += 1 + int(action)
        return np.array([self.counter[0]], np.float32), 0.0, False, False, {}


class _LockedEnv(_GlobalStateEnv):
    """Holds a lock, which cannot be copied."""

    def __init__(self):
        self.lock = threading.Lock()


for _id, _entry in (("zeroplay_test/GlobalState-v0", _GlobalStateEnv),
                    ("zeroplay_test/Locked-v0", _LockedEnv)):
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_entry, disable_env_checker=True)


def test_uncloneable_envs_say_use_muzero():
    shared = games.make("gym:zeroplay_test/GlobalState-v0")
    shared.new_initial_state().apply_action(1)  # playing works (MuZero needs nothing more)
    one_line_error("use --algo muzero", shared.check_cloneable)
    locked = games.make("gym:zeroplay_test/Locked-v0")
    state = locked.new_initial_state()
    state.apply_action(0)
    message = one_line_error("cannot be copied exactly", state.clone)
    assert "use --algo muzero" in message and "lock" in message
    one_line_error("use --algo muzero", locked.check_cloneable)


# --------------------------------------------------------------------------------- seeding


@pytest.mark.parametrize("name, module", [
    ("gym:CartPole-v1", None), ("minatar:breakout", "minatar"), ("atari:Pong", "ale_py")])
def test_same_seed_same_episode(name, module):
    if module:
        needs(module)
    game = cached(name)
    actions = np.random.default_rng(3).integers(game.num_actions, size=60).tolist()

    def episode(seed):
        state = game.new_initial_state(seed=seed)
        return [(state.observation(0), 0.0, False, False)] + record(state, actions)

    assert_same_records(episode(11), episode(11))
    assert game.new_initial_state(seed=11).seed == 11
    assert game.new_initial_state().seed == game.seed == 0
    assert_same_records(episode(None), episode(0))
    a, b = episode(11), episode(12)
    assert len(a) != len(b) or any(
        not np.array_equal(x[0], y[0]) or x[1:] != y[1:] for x, y in zip(a, b))


def test_episode_seeds():
    game = cached("gym:CartPole-v1")
    seeds = [game.episode_seed(i) for i in range(100)]
    assert seeds == [game.episode_seed(i) for i in range(100)] and len(set(seeds)) == 100
    other = cached("gym:CartPole-v1", seed=1)
    assert other.episode_seed(0) != game.episode_seed(0)
    np.testing.assert_array_equal(
        other.new_initial_state().observation(0), game.new_initial_state(seed=1).observation(0))


def test_sticky_draws_are_uniform():
    draws = np.array([_sticky_uniform(5, t) for t in range(20_000)])
    assert 0.0 <= draws.min() and draws.max() < 1.0
    assert abs((draws < 0.25).mean() - 0.25) < 0.01
    assert _sticky_uniform(5, 7) == _sticky_uniform(5, 7) != _sticky_uniform(6, 7)


# --------------------------------------------------------------- terminated and truncated


def test_truncated_at_the_time_limit():
    game = cached("gym:CartPole-v1", max_episode_steps=5)
    state = game.new_initial_state()
    for step, action in enumerate([0, 1, 0, 1, 0], start=1):
        assert not state.is_terminal() and state.current_player() == 0
        state.apply_action(action)
        assert state.episode_step == step
    assert state.truncated and not state.terminated and state.is_terminal()
    assert state.current_player() == TERMINAL and not state.legal_actions_mask().any()
    np.testing.assert_array_equal(state.returns(), [5.0])
    np.testing.assert_array_equal(state.rewards(), [1.0])
    one_line_error("already over", state.apply_action, 0)
    assert "(truncated)" in str(state)


def test_terminated_when_the_pole_falls():
    game = cached("gym:CartPole-v1")
    state = game.new_initial_state()
    while not state.is_terminal():
        assert state.legal_actions_mask().all()
        state.apply_action(1)
    assert state.terminated and not state.truncated
    assert 1 < state.episode_step < game.max_game_length
    assert state.returns()[0] == state.episode_step  # +1 per step, undiscounted
    assert "(terminated)" in str(state)


def test_pool_reward_is_the_step_reward_on_the_last_step():
    game = cached("gym:CartPole-v1", max_episode_steps=3)
    pool = game.new_pool(1)
    pool.set_state(0, game.new_initial_state())
    slot = np.array([0], np.int64)
    for expected_terminal in (False, False, True):
        reward, terminal = pool.apply(slot, np.array([0], np.int64))
        assert reward[0] == 1.0 and terminal[0] == expected_terminal


# ------------------------------------------------------------------------ names and options


def test_bad_names_and_options_give_one_line_errors():
    one_line_error("expected a registered Gymnasium env id", games.make, "gym:NoSuchEnv-v0")
    one_line_error(r"expected a discrete action space.*got Box", games.make, "gym:Pendulum-v1")
    one_line_error("expected atari:<game>", games.make, "gym:ALE/Pong-v5")
    one_line_error("bad env options", games.make, "gym:CartPole-v1", no_such_option=1)
    one_line_error("seed must be an int >= 0", games.make, "gym:CartPole-v1", seed=-1)
    one_line_error(r"discount must be in \(0, 1\]", games.make, "gym:CartPole-v1", discount=0)
    one_line_error("max_episode_steps must be", games.make, "gym:CartPole-v1",
                   max_episode_steps=0)
    one_line_error("expected one of: .*gym:<id>, minatar:<game>, atari:<Game>", games.make,
                   "gym")
    one_line_error("expected 0", cached("gym:CartPole-v1").new_initial_state().observation, 1)
    if sys.modules.get("minatar") is not None or _importable("minatar"):
        one_line_error("unknown MinAtar game 'pong'; expected one of: asterix, breakout",
                       games.make, "minatar:pong")
        one_line_error("takes the options .*sticky_action_prob.*; got frame_skip", games.make,
                       "minatar:breakout", frame_skip=4)
    if _importable("ale_py"):
        one_line_error("unknown Atari game 'NoSuchGame'", games.make, "atari:NoSuchGame")
        one_line_error("frame_stack must be an int >= 1", games.make, "atari:Pong",
                       frame_stack=0)


def _importable(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


@pytest.mark.parametrize("name, extra", [("minatar:breakout", "minatar"),
                                         ("atari:Pong", "atari")])
def test_missing_package_says_how_to_install(monkeypatch, name, extra):
    module = "minatar" if extra == "minatar" else "ale_py"
    monkeypatch.setitem(sys.modules, module, None)  # import now fails as if not installed
    message = one_line_error(f"needs the {module.replace('_', '-')} package", games.make, name)
    assert f"pip install 'zeroplay[{extra}]'" in message


def test_identity_and_pickling():
    assert games.make("gym:CartPole-v1") == cached("gym:CartPole-v1")
    assert games.make("gym:CartPole-v1", seed=1) != cached("gym:CartPole-v1")
    assert hash(games.make("gym:CartPole-v1")) == hash(cached("gym:CartPole-v1"))
    copy = pickle.loads(pickle.dumps(cached("gym:CartPole-v1", max_episode_steps=9)))
    assert copy == cached("gym:CartPole-v1", max_episode_steps=9) and copy.max_game_length == 9
    assert "GymnasiumGame('gym:CartPole-v1'" in repr(copy)


def test_importing_games_does_not_import_gymnasium():
    code = "import sys, games; assert 'gymnasium' not in sys.modules, 'gymnasium imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_render_draws_each_kind_as_rgb():
    """``state.render()`` (zeroplay serve's episode frames): Gymnasium's rgb_array, MinAtar's
    grid in colours, Atari's preprocessed frame; a gym game made without the render mode says
    how to make it."""
    cartpole = games.make("gym:CartPole-v1", render_mode="rgb_array")
    state = cartpole.new_initial_state(seed=3)
    first = state.render()
    for _ in range(8):
        state.apply_action(1)
    moved = state.clone().render()  # a clone renders its own moment
    assert np.array_equal(state.render(), moved)
    assert first.shape == moved.shape == (400, 600, 3) and first.dtype == np.uint8
    assert not np.array_equal(first, moved)
    one_line_error("render_mode='rgb_array'", cached("gym:CartPole-v1").new_initial_state().render)
    needs("minatar")
    grid = cached("minatar:breakout").new_initial_state(seed=1)
    image = grid.render()
    planes = grid.observation(0)  # [C, 10, 10]
    assert image.shape == (160, 160, 3)
    occupied = planes.any(axis=0)
    assert (image[::16, ::16].any(axis=-1) == occupied).all()  # a lit cell where a plane is set
    needs("ale_py")
    pong = cached("atari:Pong").new_initial_state(seed=1)
    assert np.array_equal(pong.render()[..., 0], pong.frame())
