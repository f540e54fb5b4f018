"""Building a TrainConfig from its layers: the dataclass defaults, the per-game files in
``selfplay/configs/``, a user's config file and ``--set section.key=value`` overrides; and the
plain-dict round trip that checkpoints use."""

from __future__ import annotations

import dataclasses
import difflib
import json
import re
import types
from pathlib import Path
from typing import Any, Literal, Mapping, Sequence, Union, get_args, get_origin, get_type_hints

from selfplay.config.sections import _SECTION_TYPES, RunConfig, TrainConfig
from selfplay.errors import ConfigError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
"""Where the per-game default files live (``default.json``, ``<game>.json``)."""


# --- keys ------------------------------------------------------------------------------------

def config_keys() -> list[str]:
    """Every valid dotted key, ``section.field``, in declaration order."""
    return [f"{section}.{f.name}" for section, cls in _SECTION_TYPES.items()
            for f in dataclasses.fields(cls)]


def _unknown_key(key: str) -> ConfigError:
    """The error for an unknown dotted key, naming the closest valid keys."""
    keys = config_keys()
    last = key.rsplit(".", 1)[-1]
    matches = [k for k in keys if k.rsplit(".", 1)[-1] == last]  # right field, wrong section
    scored = sorted(((difflib.SequenceMatcher(None, key, k).ratio(), k) for k in keys), reverse=True)
    best = scored[0][0]
    matches += [k for r, k in scored[:3] if r >= max(0.6, best - 0.1) and k not in matches]  # the clear winners only
    if matches:
        hint = "did you mean " + " or ".join(repr(k) for k in matches[:3]) + "?"
    else:
        section = key.split(".", 1)[0]
        if section in _SECTION_TYPES:
            hint = f"keys of {section!r}: " + ", ".join(f.name for f in dataclasses.fields(_SECTION_TYPES[section]))
        else:
            hint = "sections: " + ", ".join(_SECTION_TYPES)
    return ConfigError(f"unknown config key {key!r}; {hint}")


def _field_type(section: str, key: str) -> Any:
    """The type of ``section.key``; ConfigError naming the closest keys if there is none."""
    cls = _SECTION_TYPES.get(section)
    if cls is None or key not in {f.name for f in dataclasses.fields(cls)}:
        raise _unknown_key(f"{section}.{key}")
    return get_type_hints(cls)[key]


# --- building configs from nested mappings ---------------------------------------------------

_Sections = dict[str, Any]  # {section name: section dataclass}; a TrainConfig is built from it at the end


def _sections(config: TrainConfig) -> _Sections:
    return {name: getattr(config, name) for name in _SECTION_TYPES}


def _merge(sections: _Sections, data: Any) -> _Sections:
    """``sections`` with the keys of a nested mapping ``{section: {key: value}}`` replaced.

    Each changed section is rebuilt, so its types and ranges are checked here; checks across
    sections wait for the TrainConfig built at the end (overrides may pass through a mix)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"a config must be a mapping of sections, got {type(data).__name__}")
    sections = dict(sections)
    for section, values in data.items():
        if section not in _SECTION_TYPES:
            inner = values if isinstance(values, Mapping) else {}
            name = f"{section}.{next(iter(inner))}" if inner else str(section)
            raise _unknown_key(name)
        if not isinstance(values, Mapping):
            raise ConfigError(f"config section {section!r} must be a mapping of keys, "
                              f"got {values!r} ({type(values).__name__})")
        values = _legacy_keys(section, values)
        for key in values:
            _field_type(section, key)
        sections[section] = dataclasses.replace(sections[section], **values)
    return sections


def _legacy_keys(section: str, values: Mapping[str, Any]) -> Mapping[str, Any]:
    """Keys that were renamed, read as their new form (so old checkpoints and commands work):
    ``run.processes`` 1 / 2 is ``run.backend`` "local" / "process"."""
    if section != "run" or "processes" not in values:
        return values
    values = dict(values)
    processes = values.pop("processes")
    backends = {1: "local", 2: "process"}
    if isinstance(processes, bool) or processes not in backends:
        raise ConfigError(f"run.processes (now run.backend) must be 1 or 2, got {processes!r}; "
                          f"use run.backend=local or run.backend=process")
    values.setdefault("backend", backends[processes])
    return values


def config_to_dict(config: TrainConfig) -> dict[str, dict[str, Any]]:
    """``{section: {key: value}}`` of plain values (int, float, bool, str, None), for checkpoints."""
    return dataclasses.asdict(config)


def config_from_dict(data: Mapping[str, Mapping[str, Any]]) -> TrainConfig:
    """The inverse of :func:`config_to_dict`. Missing keys take their defaults (so a checkpoint
    written before a field was added still loads); unknown keys raise :class:`ConfigError`."""
    return TrainConfig(**_merge(_sections(TrainConfig()), data))


def _read_file(path: Path) -> Any:
    """The parsed contents of a JSON (or ``.toml``) config file; ConfigError if unreadable."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"config file {str(path)!r} cannot be read: {e}") from None
    if path.suffix.lower() == ".toml":
        try:
            import tomllib
        except ImportError:  # Python 3.10
            raise ConfigError(f"config file {str(path)!r}: TOML needs Python 3.11+ (tomllib); use JSON") from None
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"config file {str(path)!r} is not valid TOML: {e}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"config file {str(path)!r} is not valid JSON: {e}") from None


def _apply_file(sections: _Sections, path: Path) -> _Sections:
    try:
        data = _read_file(path)
        if isinstance(data, Mapping) and "_comment" in data:  # JSON has no comments: this key is one
            data = {k: v for k, v in data.items() if k != "_comment"}
        return _merge(sections, data)
    except ConfigError as e:
        if str(path) in str(e):
            raise
        raise ConfigError(f"config file {str(path)!r}: {e}") from None


FAMILY_PREFIXES = {"gym:": "classic", "minatar:": "minatar", "atari:": "atari"}


def game_family(game_name: str) -> str:
    """The family of a game's defaults file: "classic" (``gym:``, vector observations),
    "minatar", "atari", or "board" (native and PettingZoo board games)."""
    for prefix, family in FAMILY_PREFIXES.items():
        if game_name.startswith(prefix):
            return family
    return "board"


def _game_file(directory: Path, game_name: str) -> Path | None:
    stem = re.sub(r"[:/]", "_", game_name)  # gym:CartPole-v1 -> gym_CartPole-v1.json
    if not re.fullmatch(r"[A-Za-z0-9_\-.]+", stem) or stem.startswith("."):
        return None  # never a path outside the configs folder
    path = directory / f"{stem}.json"
    return path if path.is_file() else None


def default_config(game_name: str, algorithm: str = "alphazero") -> TrainConfig:
    """The defaults for ``game_name`` and ``algorithm``: dataclass defaults, then
    ``configs/default.json``, then the game's family file and its own file, each where there is
    one: ``configs/<family>.json`` and ``configs/<game>.json`` for AlphaZero,
    ``configs/muzero/<family>.json`` and ``configs/muzero/<game>.json`` for MuZero (the family
    from :func:`game_family`; ``:`` and ``/`` in a game's name become ``_`` in its file's)."""
    algorithms = get_args(get_type_hints(RunConfig)["algorithm"])
    if algorithm not in algorithms:
        raise ConfigError(f"unknown algorithm {algorithm!r}; expected one of "
                          f"{', '.join(algorithms)}")
    sections = _apply_file(_sections(TrainConfig()), CONFIG_DIR / "default.json")
    directory = CONFIG_DIR if algorithm == "alphazero" else CONFIG_DIR / algorithm
    files = [directory / f"{game_family(game_name)}.json", _game_file(directory, game_name)]
    for path in files:
        if path is not None and path.is_file():
            sections = _apply_file(sections, path)
    sections["run"] = dataclasses.replace(sections["run"], algorithm=algorithm)
    return TrainConfig(**sections)


# --- overrides -------------------------------------------------------------------------------

def _accepts_str(tp: Any) -> bool:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        return any(_accepts_str(a) for a in get_args(tp))
    if origin is Literal:
        return any(isinstance(a, str) for a in get_args(tp))
    return tp is str


def json_or_text(text: str) -> Any:
    """A ``key=value`` pair's value: JSON where it parses (numbers, true/false, null), else the
    text itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _parse_value(text: str, tp: Any) -> Any:
    """An override's value: :func:`json_or_text`, except that string fields keep the text as is
    (so ``name=1`` means the string "1")."""
    value = json_or_text(text)
    if value is not None and not isinstance(value, str) and _accepts_str(tp):
        return text
    return value


def apply_overrides(config: TrainConfig, overrides: Sequence[str]) -> TrainConfig:
    """``config`` with ``section.key=value`` overrides applied in order (later ones win)."""
    return TrainConfig(**_apply_overrides(_sections(config), overrides))


def _apply_overrides(sections: _Sections, overrides: Sequence[str]) -> _Sections:
    if isinstance(overrides, str):
        raise TypeError("overrides must be a sequence of 'section.key=value' strings, not one string")
    for text in overrides:
        key, sep, raw = text.partition("=")
        key = key.strip()
        try:
            if not sep or not key:
                raise ConfigError(f"malformed override {text!r}: expected section.key=value, "
                                  f"e.g. search.num_simulations=50")
            section, dot, name = key.partition(".")
            if not dot or "." in name:
                raise _unknown_key(key)
            legacy = (section, name) == ("run", "processes")  # renamed: see _legacy_keys
            value = _parse_value(raw.strip(), int if legacy else _field_type(section, name))
            sections = _merge(sections, {section: {name: value}})
        except ConfigError as e:
            if str(e).startswith("malformed override"):
                raise
            raise ConfigError(f"override {text!r}: {e}") from None
    return sections


def load_config(game_name: str, config_file: str | Path | None = None,
                overrides: Sequence[str] = (), *, algorithm: str = "alphazero") -> TrainConfig:
    """The configuration of a run: :func:`default_config` for the game and algorithm, then ``config_file``
    (JSON; TOML if its suffix is ``.toml``, where a None value is written by leaving the key
    out), then ``overrides`` (``section.key=value``; values parsed as JSON where possible).

    Raises:
      ConfigError: unknown key (with the closest valid keys), malformed override, wrong type,
        value out of range, or a config file that is missing or does not parse.
    """
    sections = _sections(default_config(game_name, algorithm))
    if config_file is not None:
        sections = _apply_file(sections, Path(config_file))
    return TrainConfig(**_apply_overrides(sections, overrides))
