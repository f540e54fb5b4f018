"""The `zeroplay` command line: a tiny subprocess smoke run of every verb, and user mistakes as
one line on stderr with exit code 2 (docs/architecture.md#contracts)."""

import io
import json
import os
import select
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

import games

from selfplay.cli import main
from selfplay.commands.evaluate import PONS_DIR, PONS_SETS
from selfplay.config import load_config
from selfplay.commands.play import play_interactive
from selfplay.training.trainer import train
from tests.conftest import TINY_TRAIN

_SCRIPT = Path(sys.executable).with_name("zeroplay")
ZEROPLAY = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "selfplay.cli"]
TINY = ["selfplay.num_parallel_games=4", "search.num_simulations=4",
        "learner.min_buffer_positions=30", "learner.batch_size=16", "run.arena_games=0",
        "network.blocks=1", "network.channels=8", "network.hidden=16"]
ANALYSIS_KEYS = {"actions", "to_play", "legal", "visits", "policy", "value", "best_action"}


def zeroplay(*args, stdin: str = "", timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*ZEROPLAY, *map(str, args)], input=stdin, capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """Tiny trained checkpoints: {"tictactoe": path, "connect4": path, "dir": a folder}."""
    root = tmp_path_factory.mktemp("cli")
    found = {"dir": root}
    for game in ("tictactoe", "connect4"):
        summary = train(game, load_config(game, None, TINY), root / game, steps=2,
                        progress=False)
        found[game] = Path(summary.checkpoint)
    return found


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    """A user's own labelled file: the first 20 positions of the shipped end-game set."""
    path = tmp_path_factory.mktemp("labelled") / "pons_L3_R1_end_easy_20.jsonl"
    lines = (PONS_DIR / "pons_L3_R1_end_easy.jsonl").read_text().splitlines()[:20]
    path.write_text("\n".join(lines) + "\n")
    return path


def _check_analysis(result: dict, moves: list[int], num_actions: int = 9):
    assert set(result) == ANALYSIS_KEYS
    assert result["actions"] == moves
    assert result["to_play"] == len(moves) % 2
    assert result["legal"] == [a for a in range(num_actions) if a not in moves]
    assert len(result["visits"]) == len(result["policy"]) == num_actions
    assert all(result["visits"][a] == 0 for a in moves)  # no visits to illegal moves
    assert sum(result["visits"]) > 0
    assert sum(result["policy"]) == pytest.approx(1.0, abs=1e-3)
    assert -1.0 <= result["value"] <= 1.0
    assert result["best_action"] in result["legal"]


def test_games_lists_the_native_games():
    done = zeroplay("games")
    assert done.returncode == 0, done.stderr
    rows = {line.split()[0]: line.split()[1:3] for line in done.stdout.splitlines()[1:]}
    assert rows["tictactoe"] == ["9", "2"]
    assert rows["connect4"] == ["7", "2"]


def test_games_names_the_three_families_with_their_extras():
    import importlib.util

    from games.adapters.gymnasium import MINATAR_GAMES

    done = zeroplay("games")
    assert done.returncode == 0, done.stderr
    output = done.stdout.splitlines()
    assert output[0].split() == ["game", "actions", "players"]
    start = next(i for i, line in enumerate(output) if line.startswith("family "))
    header, *lines = output[start:]  # the families' table follows the games' one
    assert header.split() == ["family", "extra", "installed", "games"]
    rows = {line.split()[0]: line.split()[1:] for line in lines}
    assert list(rows) == ["gym:<id>", "minatar:<game>", "atari:<Game>"]
    for family, extra, module in (("minatar:<game>", "zeroplay[minatar]", "minatar"),
                                  ("atari:<Game>", "zeroplay[atari]", "ale_py")):
        installed = importlib.util.find_spec(module) is not None
        assert rows[family][:2] == [extra, "yes" if installed else "no"]
    assert rows["gym:<id>"][:3] == ["(none", "needed)", "yes"]  # gymnasium is a dependency
    minatar_line = next(line for line in lines if line.startswith("minatar:"))
    assert all(game in minatar_line for game in MINATAR_GAMES)
    assert "ALE/<Game>-v5" in next(line for line in lines if line.startswith("atari:"))


def _description(help_text: str) -> str:
    """The paragraph after the usage lines of an argparse --help."""
    return help_text.split("\n\n")[1]


def test_help_opens_with_sentences_for_the_user():
    done = zeroplay("--help")
    assert done.returncode == 0, done.stderr
    about = " ".join(_description(done.stdout).split())
    assert about.startswith("zeroplay learns games by self-play") and about.endswith(".")
    assert "Parses arguments" not in done.stdout  # the module docstring is for developers
    for verb in ("games", "analyze", "train", "arena", "play", "eval", "serve"):
        assert verb in done.stdout
        verb_help = zeroplay(verb, "--help")
        assert verb_help.returncode == 0, verb_help.stderr
        about = " ".join(_description(verb_help.stdout).split())
        assert about[0].isupper() and about.endswith(".") and about.count(". ") >= 1, about


def test_no_help_text_points_outside_the_package():
    from selfplay.cli import build_parser

    parser = build_parser()
    texts = [parser.format_help()]
    texts += [sub.format_help() for action in parser._subparsers._group_actions
              for sub in action.choices.values()]
    assert not [text for text in texts if "../shared" in text or "/work/" in text]


def test_analyze_prints_one_object_per_line_in_order():
    lines = ["0 4", "", "0 x", "0 0", "0 3 1 4 2", "4,0", "9", "8 7 6"]
    done = zeroplay("analyze", "tictactoe", "--sims", 8, stdin="\n".join(lines) + "\n")
    assert done.returncode == 2  # some lines were bad: exit 2, after every line is answered
    assert done.stderr == ""
    results = [json.loads(line) for line in done.stdout.splitlines()]
    assert len(results) == len(lines)
    _check_analysis(results[0], [0, 4])
    _check_analysis(results[1], [])
    assert results[2] == {"error": "line 3: move 2 ('x'): expected an integer action id"}
    assert set(results[3]) == {"error"} and results[3]["error"].startswith("line 4: move 2 (0)")
    assert "illegal" in results[3]["error"]
    assert results[4]["error"].startswith("line 5: ") and "over" in results[4]["error"]
    _check_analysis(results[5], [4, 0])
    assert results[6]["error"].startswith("line 7: move 1 (9)")
    _check_analysis(results[7], [8, 7, 6])


def test_analyze_answers_a_client_line_by_line():
    """A program that writes one position and waits for its answer, as engine protocols do,
    gets each answer before it writes the next line."""
    process = subprocess.Popen([*ZEROPLAY, "analyze", "tictactoe", "--sims", "8"],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, bufsize=1)
    try:
        for moves in (["4"], ["4", "0"], ["x"], ["4", "0", "8"]):
            process.stdin.write(" ".join(moves) + "\n")
            process.stdin.flush()
            # analyze that waited for the end of its input would never answer here
            assert select.select([process.stdout], [], [], 60)[0], f"no answer to {moves}"
            answer = json.loads(process.stdout.readline())
            if moves == ["x"]:
                assert answer == {"error": "line 3: move 1 ('x'): expected an integer action id"}
            else:
                _check_analysis(answer, [int(m) for m in moves])
        process.stdin.close()
        assert process.wait(timeout=60) == 2  # one line was bad
    finally:
        process.kill()


def test_sigusr1_prints_every_threads_stack_and_the_run_goes_on():
    """`kill -USR1` on a zeroplay process that seems stuck: its stacks on stderr, and it
    carries on (here: answers the line written after the signal)."""
    process = subprocess.Popen([*ZEROPLAY, "analyze", "tictactoe", "--sims", "8"],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, bufsize=1)
    try:
        process.stdin.write("4\n")
        process.stdin.flush()
        assert select.select([process.stdout], [], [], 60)[0], "no answer to the first line"
        process.stdout.readline()  # answered: past start-up, the handler is in place
        process.send_signal(signal.SIGUSR1)
        out, err = process.communicate("4 0\n", timeout=60)
        assert process.returncode == 0 and len(out.splitlines()) == 1
        _check_analysis(json.loads(out), [4, 0])
        # where in analyze the signal lands varies; cli.main is on the stack whatever it is
        assert "most recent call first" in err and "selfplay/cli.py\", line" in err and " in main" in err, err
    finally:
        process.kill()


def test_analyze_positions_file_with_a_checkpoint_and_rollout_mix(checkpoints, tmp_path):
    positions = tmp_path / "positions.txt"
    positions.write_text("4\n0 1 3\n")
    done = zeroplay("analyze", "tictactoe", "--positions", positions, "--checkpoint",
                    checkpoints["tictactoe"], "--mix", 0.5, "--sims", 8)
    assert done.returncode == 0, done.stderr
    results = [json.loads(line) for line in done.stdout.splitlines()]
    assert len(results) == 2
    _check_analysis(results[0], [4])
    _check_analysis(results[1], [0, 1, 3])


@pytest.mark.parametrize("separator", ["\u0085", "\u2028", "\x0b", "\x0c", "\x1c", "\x1e"])
def test_analyze_answers_each_line_once_whatever_it_holds(tmp_path, separator):
    """Only \\n ends a line: a line holding another Unicode line break gets one answer (an
    error), and the lines after it keep their numbers, from a file and from a pipe alike."""
    text = f"a{separator}b\r\n3\n"
    positions = tmp_path / "positions.txt"
    positions.write_text(text, encoding="utf-8", newline="")
    for args, stdin in ((["--positions", positions], ""), ([], text)):
        done = zeroplay("analyze", "tictactoe", "--sims", 4, *args, stdin=stdin)
        results = [json.loads(line) for line in done.stdout.split("\n") if line]
        assert len(results) == 2, done.stdout
        assert results[0]["error"].startswith("line 1: ")
        _check_analysis(results[1], [3])
        assert done.returncode == 2


def test_arena_json_adds_up():
    done = zeroplay("arena", "random", "mcts:20", "--game", "tictactoe", "--games", 4, "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    (pair,) = report["pairs"]
    assert (pair["first"], pair["second"]) == ("random", "mcts:20")
    assert pair["wins"] + pair["draws"] + pair["losses"] == 4
    assert pair["score"] == pytest.approx((pair["wins"] + pair["draws"] / 2) / 4)
    assert set(report["elo"]) == {"random", "mcts:20"}
    assert report["elo"]["random"]["rating"] == 0.0  # the anchor
    for row in report["elo"].values():
        assert row["lower"] <= row["rating"] <= row["upper"]


def test_play_reprompts_on_bad_moves_and_ends(checkpoints):
    # a malformed move, a legal one, the same square again (illegal), a number out of range;
    # then every square in turn, so that a legal one always comes
    moves = ["abc", "4", "4", "99"] + [str(a) for a in range(9)] * 2
    done = zeroplay("play", "tictactoe", "--checkpoint", checkpoints["tictactoe"], "--sims", 4,
                    "--first", stdin="\n".join(moves) + "\n")
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "expected an action id, one of [0, 1, 2, 3, 4, 5, 6, 7, 8]; got 'abc'" in out
    assert "4 is not legal here; legal actions are [" in out
    assert "99 is not legal here" in out
    assert "engine plays " in out
    assert out.rstrip().splitlines()[-1] in ("you win", "you lose", "draw")
    assert "bye" not in out  # the game ended, not the input


@pytest.mark.parametrize("inputs", [[], ["quit"], ["q"], ["exit"]])
def test_play_ends_on_quit_or_end_of_input(checkpoints, capsys, inputs):
    queue = list(inputs)

    def ask(prompt):
        if not queue:
            raise EOFError
        return queue.pop(0)

    code = play_interactive(games.make("tictactoe"), str(checkpoints["tictactoe"]),
                            num_simulations=4, human_first=True, rng=np.random.default_rng(0),
                            ask=ask)
    assert code == 0
    assert capsys.readouterr().out.rstrip().endswith("bye")


def test_eval_on_a_tiny_connect4_checkpoint(checkpoints, sample):
    done = zeroplay("eval", "connect4", "--checkpoint", checkpoints["connect4"], "--benchmark",
                    sample, "--sims", 4)
    assert done.returncode == 0, done.stderr
    (line,) = done.stdout.splitlines()
    assert line.startswith(f"{sample}: ") and "/20 mistakes (" in line


def test_eval_json(checkpoints, sample, capsys):
    assert main(["eval", "connect4", "--checkpoint", str(checkpoints["connect4"]),
                 "--benchmark", str(sample), "--sims", "4", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["file"] == str(sample) and row["positions"] == 20
    assert 0 <= row["mistakes"] <= 20
    assert row["mistake_rate"] == pytest.approx(row["mistakes"] / 20)


def test_eval_pons_scores_the_six_shipped_sets(checkpoints):
    done = zeroplay("eval", "connect4", "--checkpoint", checkpoints["connect4"], "--benchmark",
                    "pons", "--limit", 3, "--sims", 2)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert [line.split(": ")[0] for line in lines] == list(PONS_SETS)
    assert all("/3 mistakes (" in line for line in lines)


def test_eval_tictactoe_measures_every_reachable_position_and_200_games(checkpoints, capsys):
    assert main(["eval", "tictactoe", "--checkpoint", str(checkpoints["tictactoe"]),
                 "--sims", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["positions"] == 4520 and result["games"] == 200
    assert 0 <= result["non_optimal"] <= 4520
    assert result["optimal_share"] == pytest.approx(1 - result["non_optimal"] / 4520)
    assert 0 <= result["losses"] + result["draws"] <= 200


def test_eval_pons_json_names_the_package_files(checkpoints, capsys):
    assert main(["eval", "connect4", "--checkpoint", str(checkpoints["connect4"]),
                 "--benchmark", "pons", "--limit", "2", "--sims", "2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [row["file"] for row in rows] == [str(PONS_DIR / f"{n}.jsonl") for n in PONS_SETS]
    assert all(row["positions"] == 2 and 0 <= row["mistakes"] <= 2 for row in rows)


# --- user mistakes: one line on stderr, exit 2 ------------------------------------------------

@pytest.fixture(scope="module")
def bad_files(checkpoints, sample):
    """Files a user may hand over by mistake."""
    root = checkpoints["dir"]
    corrupt = root / "corrupt.pt"
    corrupt.write_bytes(os.urandom(4096))
    truncated = root / "truncated.pt"
    truncated.write_bytes(checkpoints["tictactoe"].read_bytes()[:3000])
    bare = root / "bare.pt"
    torch.save({"weight": torch.zeros(3)}, bare)  # a torch file, not a checkpoint
    benchmark = root / "broken.jsonl"
    benchmark.write_text(sample.read_text().splitlines()[0] + "\n{\"moves\": \"4\"}\n")
    return {"corrupt": corrupt, "truncated": truncated, "bare": bare, "benchmark": benchmark,
            "missing": root / "missing.pt", "sample": sample, **checkpoints}


ERROR_CASES = {
    # id: (argv with {placeholders}, what the line must say)
    "analyze-unknown-game": ("analyze nogame", "unknown game 'nogame'"),
    "train-unknown-game": ("train nogame --steps 1 --run-dir {dir}/nogame", "unknown game"),
    "arena-unknown-game": ("arena random mcts:2 --game nogame", "unknown game"),
    "play-unknown-game": ("play nogame --checkpoint {tictactoe}", "unknown game"),
    "eval-other-game": ("eval othello --checkpoint {tictactoe}",
                        "connect4, exact minimax for tictactoe and episode returns"),
    "eval-tictactoe-benchmark": ("eval tictactoe --checkpoint {tictactoe} --benchmark {sample}",
                                 "--benchmark does not apply to tictactoe"),
    "play-corrupt": ("play tictactoe --checkpoint {corrupt}", "is not a torch file"),
    "play-truncated": ("play tictactoe --checkpoint {truncated}", "truncated.pt"),
    "analyze-corrupt": ("analyze tictactoe --checkpoint {corrupt}", "is not a torch file"),
    "arena-corrupt": ("arena random {corrupt} --game tictactoe", "is not a torch file"),
    "eval-corrupt": ("eval connect4 --checkpoint {corrupt} --benchmark {sample}",
                     "is not a torch file"),
    "play-other-game": ("play tictactoe --checkpoint {connect4}",
                        "is for game 'connect4', not 'tictactoe'"),
    "eval-other-game-checkpoint": ("eval connect4 --checkpoint {tictactoe} --benchmark "
                                   "{sample}", "is for game 'tictactoe', not 'connect4'"),
    "arena-other-game": ("arena random {connect4} --game tictactoe", "is for game 'connect4'"),
    "play-bare-torch-file": ("play tictactoe --checkpoint {bare}", "not a zeroplay checkpoint"),
    "analyze-bare-torch-file": ("analyze tictactoe --checkpoint {bare}",
                                "not a zeroplay checkpoint"),
    "play-missing": ("play tictactoe --checkpoint {missing}", "not found"),
    "analyze-missing": ("analyze tictactoe --checkpoint {missing}", "not found"),
    "arena-missing": ("arena random {missing} --game tictactoe", "no file"),
    "eval-missing": ("eval connect4 --checkpoint {missing} --benchmark {sample}",
                     "not found"),
    "analyze-missing-positions": ("analyze tictactoe --positions {missing}",
                                  "cannot read positions file"),
    "eval-missing-benchmark": ("eval connect4 --checkpoint {connect4} --benchmark {missing}",
                               "cannot read benchmark file"),
    "eval-unknown-benchmark": ("eval connect4 --checkpoint {connect4} --benchmark ponz",
                               "unknown benchmark 'ponz'; expected a file of labelled positions "
                               "or one of: pons, pons_L3_R1_end_easy"),
    "eval-no-benchmark": ("eval connect4 --checkpoint {connect4}", "--benchmark pons"),
    "eval-limit-episodes": ("eval gym:CartPole-v1 --checkpoint {connect4} --episodes 1 "
                            "--limit 3", "--limit is for connect4"),
    "eval-malformed-benchmark": ("eval connect4 --checkpoint {connect4} --benchmark {benchmark}",
                                 "broken.jsonl line 2"),
    "analyze-mix-without-checkpoint": ("analyze tictactoe --mix 0.5", "--mix needs --checkpoint"),
    "arena-one-player": ("arena random --game tictactoe", "at least two players"),
    "arena-same-player-twice": ("arena random random --game tictactoe", "distinct"),
    "arena-minimax-connect4": ("arena minimax random --game connect4", "tictactoe only"),
}


@pytest.mark.parametrize("case", sorted(ERROR_CASES))
def test_user_mistakes_are_one_line_and_exit_2(bad_files, capfd, case):
    template, expected = ERROR_CASES[case]
    argv = [part.format(**bad_files) for part in template.split()]
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as caught:  # a warning would be another line
        warnings.simplefilter("always")
        code = main(argv)
    out, err = capfd.readouterr()
    assert code == 2
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"zeroplay {argv[0]}: error: ")
    assert expected in lines[0]
    assert not [str(w.message) for w in caught]
    assert out == ""


@pytest.mark.parametrize("case", ["play-corrupt", "analyze-unknown-game"])
def test_user_mistakes_through_the_console_script(bad_files, case):
    template, expected = ERROR_CASES[case]
    done = zeroplay(*[part.format(**bad_files) for part in template.split()])
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert len(done.stderr.splitlines()) == 1, done.stderr
    assert expected in done.stderr


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
@pytest.mark.parametrize("algorithm", ["alphazero", "muzero"])
def test_a_checkpoint_plays_on_cuda_through_load_player(tmp_path, algorithm):
    from selfplay.arena.players import load_player

    game = games.make("tictactoe")
    summary = train("tictactoe", load_config("tictactoe", None, TINY, algorithm=algorithm),
                    tmp_path, steps=1, progress=False)
    player = load_player(summary.checkpoint, game, 8, device="cuda")
    net = player.net if algorithm == "muzero" else player.evaluator.net
    assert next(net.parameters()).is_cuda
    state = game.new_initial_state()
    assert state.legal_actions_mask()[player.choose([state], np.random.default_rng(0))[0]]


def test_the_human_at_the_terminal_is_a_player_that_asks_until_a_legal_move(capsys):
    from engine import Player
    from selfplay.commands.play import HumanPlayer, Quit

    game = games.make("tictactoe")
    state = game.state_from_actions([4])
    answers = iter(["x", "4", "0"])
    human = HumanPlayer(ask=lambda prompt: next(answers))
    assert isinstance(human, Player)
    assert human.choose([state], np.random.default_rng(0)).tolist() == [0]
    out = capsys.readouterr().out
    assert "expected an action id" in out and "4 is not legal here" in out

    def end_of_input(prompt):
        raise EOFError

    with pytest.raises(Quit):
        HumanPlayer(ask=end_of_input).choose([state], np.random.default_rng(0))


def test_the_default_leaves_per_step_leaves_small_searches_unbatched(monkeypatch, tmp_path):
    # 16 leaves in a 16-simulation PUCT search is one batched round (AlphaZero's Asterix
    # checkpoint: 2.9 against 25.8 with one leaf); the default keeps 32 rounds or more
    from selfplay import verbs

    assert [verbs.leaves_per_step(None, sims) for sims in (4, 16, 50, 64, 100, 600, 800)] == [
        1, 1, 1, 2, 3, 16, 16]
    assert verbs.leaves_per_step(None, None) == verbs.DEFAULT_LEAVES_PER_STEP  # the server's
    assert verbs.leaves_per_step(8, 16) == 8  # as the user gave it
    seen = []

    def fake_load_player(path, game, sims, **kwargs):
        seen.append((sims, kwargs["leaves_per_step"]))
        raise ValueError("stop here")

    monkeypatch.setattr("selfplay.arena.players.load_player", fake_load_player)
    monkeypatch.setattr(verbs, "trained_game", lambda name, checkpoints: games.make(name))
    checkpoint = str(tmp_path / "x.pt")
    for argv in (["eval", "gym:CartPole-v1", "--checkpoint", checkpoint, "--episodes", "2"],
                 ["eval", "gym:CartPole-v1", "--checkpoint", checkpoint, "--episodes", "2",
                  "--sims", "800"],
                 ["eval", "gym:CartPole-v1", "--checkpoint", checkpoint, "--episodes", "2",
                  "--leaves-per-step", "4"]):
        assert main(argv) == 2
    assert seen == [(50, 1), (800, 16), (50, 4)]


def test_eval_search_gumbel_plays_the_checkpoints_own_gumbel_settings_without_draws(tmp_path,
                                                                                    capsys):
    """``--search gumbel``: Gumbel's search with the run's considered actions, Q bounds, c_scale
    and rounds, and no root draws (the same move whatever the generator); PUCT's
    leaves_per_step is dropped. The default stays PUCT; an unknown search is a one-line error
    naming the choices."""
    from selfplay.arena.players import load_player

    game = games.make("gym:CartPole-v1")
    config = load_config("gym:CartPole-v1", None, [
        *TINY_TRAIN, "selfplay.segment_moves=4", "search.gumbel=true",
        "search.max_considered_actions=2", "search.gumbel_c_scale=0.1",
        "search.gumbel_batch_rounds=true"], algorithm="muzero")
    checkpoint = train("gym:CartPole-v1", config, tmp_path / "run", steps=2,
                       progress=False).checkpoint
    player = load_player(checkpoint, game, 8, search="gumbel", leaves_per_step=4)
    assert player.search_kwargs == {"dirichlet_fraction": 0.0, "temperature": 0.0,
                                    "gumbel": True, "gumbel_scale": 0.0,
                                    "max_considered_actions": 2, "q_bounds": None,
                                    "c_scale": 0.1, "batch_rounds": True}
    states = [game.new_initial_state(seed) for seed in range(6)]
    moves = {tuple(player.choose(states, np.random.default_rng(s)).tolist()) for s in range(4)}
    assert len(moves) == 1
    assert "gumbel" not in load_player(checkpoint, game, 8).search_kwargs
    with pytest.raises(ValueError, match="unknown search 'mcts' for a player; expected one of "
                                         "puct, gumbel"):
        load_player(checkpoint, game, 8, search="mcts")
    assert main(["eval", "gym:CartPole-v1", "--checkpoint", str(checkpoint), "--episodes", "1",
                 "--sims", "4", "--search", "gumbel", "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["search"] == "gumbel" and len(report["returns"]) == 1


def test_arena_and_play_search_checkpoints_with_gumbel_when_asked(checkpoints, capsys,
                                                                  monkeypatch):
    """``arena --search gumbel`` gives the checkpoint players Gumbel's search and leaves the
    others as they are (pure MCTS takes no Gumbel knobs); play's engine searches with it."""
    from selfplay.arena.matches import parse_player

    game = games.make("tictactoe")
    checkpoint = str(checkpoints["tictactoe"])
    assert parse_player(f"{checkpoint}:4", game, default_simulations=8,
                        search="gumbel").search_kwargs["gumbel"] is True
    assert "gumbel" not in parse_player(f"{checkpoint}:4", game,
                                        default_simulations=8).search_kwargs
    assert main(["arena", "mcts:4", f"{checkpoint}:4", "--game", "tictactoe", "--games", "2",
                 "--search", "gumbel", "--json"]) == 0
    pairs = json.loads(capsys.readouterr().out)["pairs"]
    assert sum(pairs[0][k] for k in ("wins", "draws", "losses")) == 2
    answers = ["0", "1", "2", "3", "5", "6", "7", "8"]  # the first legal one in turn

    def ask(prompt):
        if not answers:
            raise EOFError
        return answers.pop(0)

    from selfplay.arena.players import load_player
    from selfplay.commands import play

    engines = []
    monkeypatch.setattr(play, "load_player",
                        lambda *a, **k: engines.append(load_player(*a, **k)) or engines[-1])
    assert play_interactive(game, checkpoint, num_simulations=4, human_first=True,
                            rng=np.random.default_rng(0), ask=ask, search="gumbel") == 0
    assert "engine plays" in capsys.readouterr().out
    assert engines[0].search_kwargs["gumbel"] is True


def test_arena_analyze_and_play_build_the_game_the_checkpoint_trained_on(tmp_path, capsys,
                                                                          monkeypatch):
    """A checkpoint trained on a 5x5 gomoku (four in a row) plays a 5x5 board in arena, play and
    analyze (eval builds its game the same way), not ``games.make``'s 9x9; arena refuses
    checkpoints of one game trained with different options, naming each, and a checkpoint of
    another game stays an error."""
    from selfplay.checkpoint import load_checkpoint, save_checkpoint
    from selfplay.verbs import trained_game

    config = load_config("gomoku", None, TINY)
    small = train("gomoku", config, tmp_path / "small", steps=1, progress=False,
                  game_options={"size": 5, "k": 4}).checkpoint
    assert trained_game("gomoku", [str(small)]).num_actions == 25
    assert trained_game("gomoku", []).num_actions == 81
    assert main(["arena", f"{small}:2", "random", "--game", "gomoku", "--games", "2",
                 "--json"]) == 0
    pairs = json.loads(capsys.readouterr().out)["pairs"]
    assert sum(pairs[0][k] for k in ("wins", "draws", "losses")) == 2
    assert main(["analyze", "gomoku", "--checkpoint", str(small), "--sims", "2",
                 "--positions", str(_write(tmp_path / "lines.txt", "0 1 2\n"))]) == 0
    result = json.loads(capsys.readouterr().out.strip())
    assert len(result["visits"]) == 25
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # the first prompt ends the game
    assert main(["play", "gomoku", "--checkpoint", str(small), "--sims", "2"]) == 0
    assert "action = row * 5 + column" in capsys.readouterr().out

    loaded = load_checkpoint(small)
    other = save_checkpoint(tmp_path / "other.pt", model_state=loaded.model_state,
                            config=loaded.config, game="gomoku",
                            game_options={"size": 5, "k": 3}, step=1, network_version=1,
                            network_spec=loaded.network_spec)
    assert main(["arena", str(small), str(other), "--game", "gomoku", "--games", "2"]) == 2
    error = capsys.readouterr().err.strip()
    assert "trained with different game options, expected one game for all" in error
    assert "{'size': 5, 'k': 4}" in error and "{'size': 5, 'k': 3}" in error
    assert len(error.splitlines()) == 1
    assert main(["arena", str(small), "random", "--game", "connect4", "--games", "2"]) == 2
    assert "is for game 'gomoku', not 'connect4'" in capsys.readouterr().err


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_leaves_per_step_with_a_gumbel_search_is_a_one_line_error(checkpoints, capsys):
    """eval and play: ``--leaves-per-step`` batches PUCT's leaves only, so asking for it with
    ``--search gumbel`` is refused before anything is loaded, not dropped in silence."""
    checkpoint = str(checkpoints["tictactoe"])
    for argv in (["eval", "tictactoe", "--checkpoint", checkpoint, "--search", "gumbel",
                  "--leaves-per-step", "4"],
                 ["play", "tictactoe", "--checkpoint", checkpoint, "--search", "gumbel",
                  "--leaves-per-step", "4"]):
        assert main(argv) == 2
        error = capsys.readouterr().err.strip()
        assert error.endswith("--leaves-per-step 4 batches a PUCT search's leaves; --search "
                              "gumbel batches its rounds of sequential halving instead: "
                              "expected one of the two, got both")
        assert len(error.splitlines()) == 1
