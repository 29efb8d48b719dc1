"""A run directory's config.json read back and checked: every key it must hold present, every
known setting of the type its flag takes, each fault named in one line."""

from __future__ import annotations

import json
import types
import typing
from pathlib import Path

# what every config.json train.py ever wrote holds (later settings fall back to defaults)
REQUIRED = ("env", "backend", "seed", "total_steps", "num_envs", "n_cycles", "n_batches",
            "batch_size", "buffer_size")


class ConfigError(ValueError):
  """An unreadable or invalid config.json; the message is one line."""


def setting_types() -> dict:
  """{setting: type hint} of the run's and the agent's settings as config.json holds them."""
  from agents.config import AgentConfig
  from agents.train_settings import TrainArgs
  hints = {k: v for k, v in typing.get_type_hints(TrainArgs).items() if k != "agent"}
  return {**hints, **typing.get_type_hints(AgentConfig), "backend": str}


def fits(value, hint) -> bool:
  """Whether a JSON value is one of hint's type (JSON lists stand for tuples)."""
  origin, arms = typing.get_origin(hint), typing.get_args(hint)
  if origin in (typing.Union, types.UnionType):
    return any(fits(value, a) for a in arms)
  if hint is type(None):
    return value is None
  if hint is bool:
    return isinstance(value, bool)
  if hint is int:
    return isinstance(value, int) and not isinstance(value, bool)
  if hint is float:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
  if hint is str:
    return isinstance(value, str)
  if origin is tuple:
    if not isinstance(value, (list, tuple)):
      return False
    if len(arms) == 2 and arms[1] is Ellipsis:
      return all(fits(v, arms[0]) for v in value)
    return len(value) == len(arms) and all(fits(v, a) for v, a in zip(value, arms))
  return True  # a type this check does not know: left to the settings' own checks


def type_name(hint) -> str:
  return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def problems(settings, required=REQUIRED) -> list[str]:
  """What is wrong with a parsed config.json, one entry per fault."""
  if not isinstance(settings, dict):
    return [f"it holds a {type(settings).__name__}, not the object of a run's settings"]
  found = [f"{k} is missing" for k in required if k not in settings]
  for k, hint in setting_types().items():
    if k in settings and not fits(settings[k], hint):
      found.append(f"{k} must be {type_name(hint)}, got {settings[k]!r}")
  return found


def read_config(path: Path, required=REQUIRED) -> dict:
  """The settings of a config.json, or ConfigError naming every fault in one line (required:
  the keys it must hold; those present are checked by type either way)."""
  path = Path(path)
  try:
    settings = json.loads(path.read_text())
  except FileNotFoundError:
    raise ConfigError(f"{path} does not exist") from None
  except (OSError, UnicodeDecodeError) as e:
    raise ConfigError(f"{path} cannot be read ({type(e).__name__}: {e})") from None
  except json.JSONDecodeError as e:
    raise ConfigError(f"{path} is not valid JSON ({e})") from None
  found = problems(settings, required)
  if found:
    raise ConfigError(f"{path} is not a valid run config: {'; '.join(found)}")
  return settings
