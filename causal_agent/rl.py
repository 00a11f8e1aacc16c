"""Trained stable-baselines3 agents as retry policies (the ``rl`` extra: ``pip install
'pouring-spill[rl]'``): where a training run of ``benchmarks/rl_train.py`` keeps its
checkpoints, and loading one as a ``RetryPolicy``.

A run lives in ``<rl_dir>/<algo>[-<config>]-s<seed>/``: ``state.json`` (pours, wall time, the
latest checkpoint) and snapshots ``model-<pours>p.zip`` with their state beside them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Final

from pouring_env.adapters import RLRetryPolicy
from pouring_env.paths import SOURCE_ROOT

ALGO_NAMES: Final = ("ppo", "sac")
DEFAULT_RL_DIR: Final = SOURCE_ROOT / "benchmarks" / "results" / "rl-v2"
"""The published runs (sealed benchmark v2), in the source tree of an editable install."""


HYPERPARAMETERS: Final[dict[str, dict[str, dict[str, Any]]]] = {
    # "default": the settings of the first benchmark (small networks, short horizons: episodes
    # last a few retries, so a discount of 0.9 and updates every few hundred steps)
    "ppo": {
        "default": {"n_steps": 64, "batch_size": 64, "n_epochs": 10, "learning_rate": 3e-4, "ent_coef": 0.0},
        # candidate for the choice on data/val: more exploration, longer rollouts
        "explore": {
            "n_steps": 128,
            "batch_size": 64,
            "n_epochs": 10,
            "learning_rate": 3e-4,
            "ent_coef": 0.01,
        },
    },
    "sac": {
        "default": {"learning_starts": 128, "batch_size": 64, "learning_rate": 3e-4, "gradient_steps": -1},
        # candidate: slower, steadier updates (the default's stochastic success fell while training)
        "steady": {"learning_starts": 256, "batch_size": 256, "learning_rate": 1e-4, "gradient_steps": 1},
    },
}
"""Named hyperparameter sets per algorithm; which one the benchmark uses is chosen on data/val."""


def algorithms() -> dict[str, Any]:
    """The SB3 classes by name.

    Raises:
        ImportError: stable-baselines3 is not installed (the ``rl`` extra).
    """
    try:
        from stable_baselines3 import PPO, SAC
    except ImportError as err:
        raise ImportError("RL policies need the rl extra: pip install 'pouring-spill[rl]'") from err
    return {"ppo": PPO, "sac": SAC}


def run_dir(out_dir: Path, algo: str, seed: int, config: str = "default") -> Path:
    """Where one training run lives: ``out_dir/ppo-s0``, ``out_dir/ppo-explore-s0`` etc."""
    return out_dir / (f"{algo}-s{seed}" if config == "default" else f"{algo}-{config}-s{seed}")


def snapshot_path(algo_dir: Path, pours: int) -> Path:
    """The copy of a run's model kept at ``pours``; its state beside it (``.json``)."""
    return algo_dir / f"model-{pours}p.zip"


def snapshot_pours(path: Path) -> int | None:
    """The pours of a snapshot file named by ``snapshot_path`` (None for any other file)."""
    stem = path.name.removeprefix("model-").removesuffix("p.zip")
    return int(stem) if path.name == f"model-{stem}p.zip" and stem.isdigit() else None


def model_path(algo_dir: Path, state: dict[str, Any]) -> Path:
    """The checkpoint ``state`` names (runs saved before per-chunk files: ``model.zip``)."""
    return algo_dir / state.get("model_file", "model.zip")


def policy_name(algo: str, seed: int, config: str = "default") -> str:
    """A run's name as a policy: ``rl-ppo-s0``, ``rl-ppo-explore-s0``; add ``-stochastic`` or
    ``@pours`` to pick its actions or a snapshot (``causal_agent.policies``)."""
    return f"rl-{run_dir(Path(), algo, seed, config).name}"


def train_command(algo: str, seed: int, config: str, budget: int, out_dir: Path) -> str:
    """The command that trains (or continues) one run to ``budget`` pours."""
    return (
        f"python -m benchmarks.rl_train --algo {algo} --config {config} --seed {seed} "
        f"--budget {budget} --out-dir {out_dir}"
    )


def load_policy(
    algo: str,
    seed: int = 0,
    out_dir: Path = DEFAULT_RL_DIR,
    config: str = "default",
    deterministic: bool = True,
    snapshot: int | None = None,
) -> RLRetryPolicy:
    """A trained agent as a ``RetryPolicy``, named with its seed and the pours its training
    used (``rl-ppo-s0-3012p``; ``rl-ppo-explore-s0-...`` for another hyperparameter set, and a
    ``-stochastic`` suffix when its actions are sampled). ``snapshot``: the copy kept at that
    many pours instead of the latest checkpoint.

    Raises:
        ValueError: an unknown algorithm.
        FileNotFoundError: no such run or snapshot (the message names the training command).
    """
    if algo not in ALGO_NAMES:
        raise ValueError(f"algo must be one of {list(ALGO_NAMES)}, got {algo!r}")
    algo_dir = run_dir(out_dir, algo, seed, config)
    if not (algo_dir / "state.json").exists():
        raise FileNotFoundError(
            f"no trained {algo} agent in {algo_dir}; train one: "
            + train_command(algo, seed, config, 10_000, out_dir)
        )
    if snapshot is None:
        state = json.loads((algo_dir / "state.json").read_text())
        path = model_path(algo_dir, state)
        if not path.exists():
            kept = sorted(p.name for p in algo_dir.glob("model-*p.zip"))
            raise FileNotFoundError(
                f"{algo_dir} keeps no latest checkpoint ({path.name}); name a snapshot with @pours, "
                f"one of {kept}"
            )
    else:
        path = snapshot_path(algo_dir, snapshot)
        if not path.exists():
            raise FileNotFoundError(f"no snapshot at {snapshot} pours in {algo_dir}")
        state = json.loads(path.with_suffix(".json").read_text())
    model = algorithms()[algo].load(path, device="cpu")
    max_retries = int(state.get("args", {}).get("max_retries", 5))
    return RLRetryPolicy(
        model,
        action_scaled=True,
        max_retries=max_retries,
        name=f"{policy_name(algo, seed, config)}-{state['pours']}p{'' if deterministic else '-stochastic'}",
        training_pours=int(state["pours"]),
        training_wall_s=float(state["wall_s"]),
        deterministic=deterministic,
    )
