"""Training recipes: one YAML file per recipe under ``training/recipes/``, run by ``sma-gym train
--recipe NAME`` (``--recipe list`` lists them).

A recipe file holds ``description`` (one line), ``algo`` (one of `training.learners.TRAIN_ALGOS`),
``env`` (a registered env id), optionally ``eval_freq`` (agent steps between evaluations), and
``hyperparams``: one RL-Zoo entry as in ``training/hyperparams/*.yml`` (``n_timesteps``,
``policy``, ``n_envs``, ``normalize``, ``env_kwargs``, ``env_wrapper``, the algorithm's keywords).
Nothing here imports torch, JAX or SB3.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from training.learners import TRAIN_ALGOS

__all__ = ["RECIPES_DIR", "Recipe", "read_recipe", "recipe_names"]

RECIPES_DIR = Path(__file__).with_name("recipes")
KEYS = ("description", "algo", "env", "eval_freq", "hyperparams")


@dataclass(frozen=True)
class Recipe:
    """One recipe file, read and checked (see the module docstring)."""

    name: str
    path: Path
    description: str
    algo: str
    env_id: str
    hyperparams: Mapping[str, Any]
    eval_freq: int | None = None


def recipe_names(folder: Path = RECIPES_DIR) -> list[str]:
    """The recipes of ``folder``, sorted: the stems of its ``*.yml`` files."""
    return sorted(p.stem for p in folder.glob("*.yml"))


def read_recipe(name: str, folder: Path = RECIPES_DIR) -> Recipe:
    """The recipe ``name`` of ``folder``; a ValueError names an unknown recipe (and the known
    ones) or the key of the file that is wrong."""
    names = recipe_names(folder)
    if name not in names:
        raise ValueError(
            f"unknown recipe {name!r}; the recipes are {', '.join(names)} (sma-gym train --recipe list)"
        )
    path = folder / f"{name}.yml"
    table = yaml.safe_load(path.read_text())
    if not isinstance(table, Mapping):
        raise ValueError(f"recipe {path} must be a mapping of {KEYS}, got {table!r}")
    unknown = sorted(set(table) - set(KEYS))
    missing = sorted({"description", "algo", "env", "hyperparams"} - set(table))
    if unknown or missing:
        raise ValueError(
            f"recipe {path}: unknown key(s) {unknown}, missing key(s) {missing}; expected {KEYS}"
        )
    description, algo, env_id = table["description"], table["algo"], table["env"]
    if not isinstance(description, str) or "\n" in description.strip() or not description.strip():
        raise ValueError(f"recipe {path}: description must be one line of text, got {description!r}")
    if algo not in TRAIN_ALGOS:
        raise ValueError(f"recipe {path}: algo must be one of {TRAIN_ALGOS}, got {algo!r}")
    if not isinstance(env_id, str):
        raise ValueError(f"recipe {path}: env must be an env id, got {env_id!r}")
    if not isinstance(table["hyperparams"], Mapping):
        raise ValueError(
            f"recipe {path}: hyperparams must be an RL-Zoo entry (a mapping), got {table['hyperparams']!r}"
        )
    eval_freq = table.get("eval_freq")
    if eval_freq is not None and (
        isinstance(eval_freq, bool) or not isinstance(eval_freq, int) or eval_freq < 1
    ):
        raise ValueError(f"recipe {path}: eval_freq must be an integer >= 1, got {eval_freq!r}")
    return Recipe(name, path, description.strip(), algo, env_id, dict(table["hyperparams"]), eval_freq)
