"""Trained stable-baselines3 agents as retry policies (the ``rl`` extra: ``pip install
'pouring-spill[rl]'``): the named hyperparameter sets, where a training run
(``causal_agent.rl.training``, ``pouring-spill train-rl``) keeps its checkpoints, and loading one,
or any SB3 ``.zip`` trained on ``PouringSpill-v1``, as a ``RetryPolicy``.

A run lives in ``<rl_dir>/<algo>[-<config>]-s<seed>/``: ``state.json`` (pours, wall time, the
latest checkpoint) and snapshots ``model-<pours>p.zip`` with their state beside them. The
snapshots behind published rows ship with the package (``PUBLISHED_DIR``), so they load by name
from any directory: ``make_policy("rl-sac-pendulum-s0@2000")``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Final

import numpy as np

from pouring_env.adapters import RLRetryPolicy
from pouring_env.params import to_unit
from pouring_env.task import FailedTrial, Proposal, RetryEpisode
from pouring_env.worlds import DESIGN_WORLDS

ALGO_NAMES: Final = ("ppo", "sac", "td3", "tqc")
CONTRIB: Final = ("tqc",)
"""The algorithms of sb3-contrib (installed with the ``rl`` extra)."""
RUN_KEYS: Final = ("observation", "offline", "action_noise", "worlds")
"""Keys of a set in ``CONFIGS`` that are the run's, not the SB3 class's: the env's observation
(``pouring_env.task.OBSERVATIONS``), the offline stage (``causal_agent.rl.relabel.Offline``'s
fields), the scale of a Gaussian action noise (TD3) and the worlds of domain randomization (one
env per world, ``PouringSpill-v2`` resetting from that world's pours; ``n_envs`` their number)."""
PUBLISHED_DIR: Final = Path(__file__).resolve().parent / "published"
"""The snapshots behind published rows, shipped with the package (the default ``rl_dir``)."""
TRAIN_DIR: Final = Path("runs/rl")
"""Where ``pouring-spill train-rl`` trains unless told otherwise (under the current directory)."""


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
"""The sets of the first RL runs (``PouringSpill-v0``, discount 0.9, networks [64, 64]; trained
at commit 38d0bdf, whose training code is gone): kept to name and load those runs."""

CHUNK_STEPS: Final = 500
"""Retry steps between checkpoints of a v1 run: every PPO ``n_steps`` below divides it, so a
chunk ends on a rollout boundary and snapshots fall exactly on their marks."""

_PPO: Final = {"n_epochs": 10, "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0}
"""What every PPO set shares unless it says otherwise (SB3's defaults)."""
_SAC: Final = {
    "learning_rate": 3e-4,
    "batch_size": 256,
    "learning_starts": 100,
    "gamma": 0.99,
    "train_freq": 1,
    "gradient_steps": 1,
    "buffer_size": 100_000,
}
"""SB3's SAC defaults as RL Zoo uses them for the MuJoCo tasks (learning_starts 10,000 of 1e6 steps
there: 1%, so 100 here), which every SAC set starts from."""

_TD3: Final = {**_SAC, "learning_rate": 1e-3, "action_noise": 0.1}
"""SB3's TD3 as RL Zoo runs it on the MuJoCo tasks: SAC's shared off-policy values, learning
rate 1e-3 and a Gaussian action noise of scale 0.1 (``action_noise``)."""
OFFLINE: Final = {"transitions": 100_000, "gradient_steps": 10_000, "dataset": "train"}
"""The offline stage of the relabelled sets (``causal_agent.rl.relabel.Offline``)."""
UTDS: Final = (1, 5, 20)
"""Updates per pour of the relabelled sets' online fine-tuning."""


def _relabelled(base: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The sets that learn from the training pours first (``OFFLINE``: the causal agent's 6,000
    pours, relabelled), then fine-tune online: the last-pour or the history observation
    (``relabel``, ``relabel-history``), the online updates per pour ``UTDS`` (``-utd5``...; 1
    unnamed); no warm-up (the buffer is full) and room for the online steps in it."""
    sets = {}
    for obs in ("last", "history"):
        for utd in UTDS:
            name = "relabel" + ("-history" if obs == "history" else "") + (f"-utd{utd}" if utd > 1 else "")
            sets[name] = {**base, "learning_starts": 0, "buffer_size": 200_000, "gradient_steps": utd,
                          "observation": obs, "offline": dict(OFFLINE)}  # fmt: skip
    return sets


def _randomized(relabelled: dict[str, Any], utd: int) -> dict[str, Any]:
    """A relabelled set trained online across the design worlds (domain randomization: one
    ``PouringSpill-v2`` env per world of ``DESIGN_WORLDS``, stepped together) at ``utd`` updates
    per pour: SB3 makes ``gradient_steps`` updates per step of all the envs, so the set's
    ``gradient_steps`` is ``utd`` times the worlds (``updates_per_pour``)."""
    return {**relabelled, "worlds": list(DESIGN_WORLDS), "gradient_steps": utd * len(DESIGN_WORLDS)}


def updates_per_pour(kwargs: dict[str, Any]) -> int:
    """The gradient updates a set makes per pour (its ``gradient_steps`` per step of its envs,
    one per world for a domain-randomized set; SB3's -1, as many as the pours, is 1)."""
    steps = int(kwargs.get("gradient_steps", 1))
    return 1 if steps == -1 else max(1, steps // len(kwargs.get("worlds") or (None,)))


_SAC_RELABELLED: Final = _relabelled({**_SAC, "learning_rate": 1e-3})
"""SAC's relabelled sets (RL Zoo's Pendulum learning rate)."""

CONFIGS: Final[dict[str, dict[str, dict[str, Any]]]] = {
    # Fixed before any run was trained. Complete keyword arguments of the SB3 class (the training
    # code adds seed and device only), each set written as what it changes from the shared values.
    # PPO n_steps must divide CHUNK_STEPS; where a source's value does not, the nearest divisor is
    # taken (noted).
    "ppo": {
        # the sealed v2 run's "default" (n_steps 64 -> 50)
        "prev": {
            **_PPO,
            "n_steps": 50,
            "batch_size": 50,
            "learning_rate": 3e-4,
            "gamma": 0.9,
            "policy_kwargs": {"net_arch": [64, 64]},
        },
        # RL Zoo's tuned Pendulum-v1 (n_steps 1024 x 4 envs -> 500 x 1, batch 64 -> 100)
        "pendulum": {
            **_PPO,
            "n_steps": 500,
            "batch_size": 100,
            "learning_rate": 1e-3,
            "gamma": 0.9,
            "use_sde": True,
            "sde_sample_freq": 4,
        },
        # SB3's defaults, which RL Zoo uses for the MuJoCo tasks (n_steps 2048 -> 500, batch 64 -> 100)
        "sb3": {**_PPO, "n_steps": 500, "batch_size": 100, "learning_rate": 3e-4, "gamma": 0.99},
        # the benchmark's own discount (undiscounted returns), short rollouts
        "undiscounted": {**_PPO, "n_steps": 100, "batch_size": 50, "learning_rate": 3e-4, "gamma": 1.0},
        # larger steps: learning rate 1e-3, clip 0.3
        "fast": {
            **_PPO,
            "n_steps": 100,
            "batch_size": 50,
            "learning_rate": 1e-3,
            "gamma": 0.99,
            "clip_range": 0.3,
        },
        # smaller steps, more exploration: learning rate 1e-4, clip 0.1, entropy bonus 0.01
        "careful": {
            **_PPO,
            "n_steps": 250,
            "batch_size": 50,
            "learning_rate": 1e-4,
            "gamma": 1.0,
            "clip_range": 0.1,
            "ent_coef": 0.01,
        },
    },
    "sac": {
        # the sealed v2 run's "default" (one update per step)
        "prev": {
            **_SAC,
            "batch_size": 64,
            "learning_starts": 128,
            "gamma": 0.9,
            "policy_kwargs": {"net_arch": [64, 64]},
        },
        "sb3": dict(_SAC),
        # RL Zoo's Pendulum-v1: SB3's defaults with learning rate 1e-3
        "pendulum": {**_SAC, "learning_rate": 1e-3},
        # the benchmark's own discount
        "undiscounted": {**_SAC, "gamma": 1.0},
        # a higher entropy target (-1 against the default -dim(A) = -3): more exploration
        "explore": {**_SAC, "gamma": 0.9, "target_entropy": -1.0},
        # more updates per pour (4), the pours being the cost; a lower entropy target (-6)
        "utd4": {**_SAC, "gradient_steps": 4, "target_entropy": -6.0},
        **_SAC_RELABELLED,
        # the relabelled history set trained across the design worlds, 5 updates per pour (the
        # adaptation study's RL baseline: frozen, then fine-tuned with its buffer kept)
        "relabel-history-dr": _randomized(_SAC_RELABELLED["relabel-history"], 5),
    },
    # TD3 with RL Zoo's MuJoCo settings (learning rate 1e-3, Gaussian exploration noise 0.1)
    "td3": _relabelled({**_TD3}),
    # TQC (sb3-contrib) with RL Zoo's MuJoCo settings (SAC's, 25 quantiles, 2 dropped per net)
    "tqc": _relabelled({**_SAC, "learning_rate": 1e-3, "top_quantiles_to_drop_per_net": 2}),
}
"""Named hyperparameter sets for ``PouringSpill-v1`` (``causal_agent.rl.training.Run``'s
``config``), each with its source in a comment: six per algorithm for the search
(``SEARCH_SETS``), and the relabelled sets of SAC, TD3 and TQC (``_relabelled``)."""

SEARCH_SETS: Final = {
    a: tuple(c for c in CONFIGS[a] if "offline" not in CONFIGS[a][c]) for a in ("ppo", "sac")
}
"""The sets of the pre-registered RL search on v1 (six per algorithm; the relabelled sets came
later and are not among them)."""

SNAPSHOTS: Final = (1000, 2000, 3000, 10_000, 30_000, 50_000)
"""Retry steps at which a v1 run keeps a copy of its model (the learning curve's points)."""


def algorithms(contrib_only: bool = False) -> dict[str, Any]:
    """The SB3 (and sb3-contrib) classes by name.

    Raises:
        ImportError: stable-baselines3 or sb3-contrib is not installed (the ``rl`` extra).
    """
    try:
        from sb3_contrib import TQC
        from stable_baselines3 import PPO, SAC, TD3
    except ImportError as err:
        raise ImportError("RL policies need the rl extra: pip install 'pouring-spill[rl]'") from err
    contrib = {"tqc": TQC}
    return contrib if contrib_only else {"ppo": PPO, "sac": SAC, "td3": TD3, **contrib}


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


def train_command(algo: str, seed: int, config: str, steps: int, out_dir: Path) -> str:
    """The command that trains (or continues) one run to ``steps`` retry steps, from any
    directory (a run of a set of ``CONFIGS``; the first runs' sets cannot be trained again)."""
    return (
        f"pouring-spill train-rl --algo {algo} --config {config} --seed {seed} "
        f"--steps {steps} --out-dir {out_dir}"
    )


def load_policy(
    algo: str,
    seed: int = 0,
    out_dir: Path = PUBLISHED_DIR,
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
    return _load(algo, seed, out_dir, config, deterministic, snapshot)[0]


def _load(
    algo: str, seed: int, out_dir: Path, config: str, deterministic: bool, snapshot: int | None
) -> tuple[RLRetryPolicy, dict[str, Any]]:
    """``load_policy``'s policy and the run's state it was loaded with (the snapshot's, or the
    latest checkpoint's)."""
    if algo not in ALGO_NAMES:
        raise ValueError(f"algo must be one of {list(ALGO_NAMES)}, got {algo!r}")
    algo_dir = run_dir(out_dir, algo, seed, config)
    kept = sorted(s for s in (snapshot_pours(q) for q in algo_dir.glob("model-*p.zip")) if s)
    if not (algo_dir / "state.json").exists() and not kept:
        published = sorted(p.name for p in PUBLISHED_DIR.glob("*-s*") if p.is_dir())
        where = TRAIN_DIR if out_dir == PUBLISHED_DIR else out_dir
        how = (
            f"train it: {train_command(algo, seed, config, snapshot or 10_000, where)}, then load it "
            f"from there (--rl-dir {where})"
            if config in CONFIGS.get(algo, {})
            else "pass --rl-dir (rl_dir=) to a folder holding it"
        )
        raise FileNotFoundError(
            f"no trained {algo} run {algo_dir.name!r} in {out_dir}; {how}. The published runs "
            f"(shipped, loadable by name): {published}"
        )
    if snapshot is None:
        if not (algo_dir / "state.json").exists():
            raise FileNotFoundError(f"{algo_dir} keeps only snapshots: name one with @pours, one of {kept}")
        state = json.loads((algo_dir / "state.json").read_text())
        path = model_path(algo_dir, state)
        if not path.exists():
            raise FileNotFoundError(
                f"{algo_dir} keeps no latest checkpoint ({path.name}); name a snapshot with @pours, "
                f"one of {kept}"
            )
    else:
        path = snapshot_path(algo_dir, snapshot)
        if not path.exists():
            raise FileNotFoundError(f"no snapshot at {snapshot} pours in {algo_dir}; it keeps {kept}")
        state = json.loads(path.with_suffix(".json").read_text())
    model = algorithms()[algo].load(path, device="cpu")
    max_retries = int(state.get("args", {}).get("max_retries", 5))
    hyper = state.get("hyperparameters", {})
    policy = RLRetryPolicy(
        model,
        action_scaled=True,
        max_retries=max_retries,
        name=f"{policy_name(algo, seed, config)}-{state['pours']}p{'' if deterministic else '-stochastic'}",
        training_pours=training_pours(state),
        training_wall_s=float(state["wall_s"]),
        deterministic=deterministic,
        observation=str(hyper.get("observation", "last")),
    )
    return policy, state


def training_pours(state: dict[str, Any]) -> int:
    """The simulator pours a run learned from: its own (``state["pours"]``) plus, with an offline
    stage, every pour of the dataset it relabelled (a bank's pours that resets only draw from
    are not counted: the learner never sees them)."""
    offline = state.get("offline")
    if not offline:
        return int(state["pours"])
    # the relabelled dataset's pours (runs of the first offline code, on data/train, kept none)
    relabelled = offline["pours"] if "pours" in offline else state["bank"]["pours"]  # not eagerly:
    # a domain-randomized run's bank is per world, with no "pours" of its own
    return int(state["pours"]) + int(relabelled)


def zip_algorithm(path: Path) -> str:
    """The algorithm (``"ppo"``, ``"sac"``) an SB3 ``.zip`` was saved by, read from its policy
    class.

    Raises:
        ValueError: not an SB3 file, or one of another algorithm.
    """
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is not a stable-baselines3 .zip ({err})") from err
    module = str(data.get("policy_class", {}).get("__module__", ""))
    found = [a for a in ALGO_NAMES if f".{a}." in f".{module}."]
    if not found:
        raise ValueError(
            f"{path} was saved by {module or 'an unknown class'}; the algorithm must be one of "
            f"{list(ALGO_NAMES)}: name it (path.zip:sac)"
        )
    return found[0]


def load_zip(path: Path, algo: str | None = None, deterministic: bool = True) -> RLRetryPolicy:
    """A user's SB3 model trained on ``PouringSpill-v1`` (actions in [-1, 1] for rc, fu, rd; the
    env's observation) as a ``RetryPolicy`` named ``rl-zip-<file stem>``.

    Args:
        algo: ``"ppo"`` or ``"sac"`` (default: read from the file).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not an SB3 file, an unknown algorithm, or spaces that are not v1's.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no SB3 model file {path}")
    algo = algo or zip_algorithm(path)
    if algo not in ALGO_NAMES:
        raise ValueError(f"algo must be one of {list(ALGO_NAMES)}, got {algo!r}")
    model = algorithms()[algo].load(path, device="cpu")
    action_shape = tuple(getattr(model.action_space, "shape", ()) or ())
    if action_shape != (3,):
        raise ValueError(
            f"{path}: its actions have shape {action_shape}; a PouringSpill-v1 agent sets rc, fu, rd: (3,)"
        )
    suffix = "" if deterministic else "-stochastic"
    return RLRetryPolicy(
        model, action_scaled=True, name=f"rl-zip-{path.stem}{suffix}", deterministic=deterministic
    )


class OnlineRL(RLRetryPolicy):
    """A trained off-policy SB3 agent (SAC) that goes on learning from the pours of its own
    sequence through the ``observe`` hook (``pouring_env.adaptation``): every retry becomes a
    transition (observation, action, the task's reward, next observation, end of episode, as
    ``PouringSpill-v1`` would give it) in a replay buffer that starts empty, followed by
    ``gradient_steps`` SB3 updates once it holds ``learning_starts`` transitions. With ``kept``
    (the training run, and ``kept_steps`` its snapshot's retry steps), the buffer starts as that
    run's held it at the snapshot (``training.kept_buffer``: its offline transitions and the
    recorded transitions of its chunks), so fine-tuning goes on from the data it learned from.

    Raises:
        TypeError: the model has no replay buffer (PPO: on-policy, it cannot learn from a few
            dozen transitions without a rollout of ``n_steps``).
    """

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    def __init__(
        self,
        policy: RLRetryPolicy,
        gradient_steps: int = 1,
        learning_starts: int = 8,
        seed: int = 0,
        name: str | None = None,
        kept: Any = None,
        kept_steps: int | None = None,
    ) -> None:
        model = policy.predictor
        if not hasattr(model, "replay_buffer") or not hasattr(model, "train"):
            raise TypeError("online fine-tuning needs an off-policy SB3 model with a replay buffer (SAC)")
        super().__init__(
            model,
            policy.correct,
            policy.action_scaled,
            policy.max_retries,
            name or f"{policy.name}-online",
            policy.info.training_pours,
            policy.info.training_wall_s,
            deterministic=policy.deterministic,
            observation=policy.observation,
        )
        from stable_baselines3.common.logger import configure

        model.set_logger(configure(None, []))  # type: ignore[attr-defined]  # train() logs
        model.set_random_seed(seed)  # type: ignore[attr-defined]
        self.gradient_steps, self.learning_starts = gradient_steps, learning_starts
        if kept is not None:
            from causal_agent.rl.training import kept_buffer

            self.kept = f"{kept.dir.name}@{kept_steps}"  # what the buffer started from (fingerprint)
            kept_buffer(model, kept, kept_steps)  # type: ignore[arg-type]
        self.episode: RetryEpisode | None = None
        self._pending: tuple[np.ndarray, np.ndarray] | None = None
        self.updates = 0

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        prop = super().propose(trial, rng)
        assert prop.params is not None
        action = [float(to_unit(n, prop.params[n])) for n in self.correct]
        self._pending = (
            trial.to_observation(self.max_retries, self.observation),
            np.asarray(action, dtype=np.float32),
        )
        return prop

    def observe(self, pour: Any) -> None:
        """A first pour starts the episode's bookkeeping; a retry is a transition, then updates."""
        if pour.selected:
            self.episode = RetryEpisode(
                pour.params,
                rv=pour.rv,
                spilled=True,
                spilled_fraction=pour.spilled_fraction,
                max_retries=self.max_retries,
            )
            self._pending = None
            return
        if self.episode is None or self._pending is None:
            return
        t = self.episode.record(
            pour.params, spilled=pour.spilled, spilled_fraction=pour.spilled_fraction, rv=pour.rv
        )
        obs, action = self._pending
        self._pending = None
        buffer = self.predictor.replay_buffer  # type: ignore[attr-defined]
        done = np.array([t.terminated or t.truncated])  # the end is part of the task (v1)
        buffer.add(
            obs[None],
            self.episode.observation(self.observation)[None],
            action[None],
            np.array([t.reward]),
            done,
            [{}],
        )
        if buffer.size() >= self.learning_starts:
            self.predictor.train(gradient_steps=self.gradient_steps, batch_size=self.predictor.batch_size)  # type: ignore[attr-defined]
            self.updates += self.gradient_steps


def kept_online(
    algo: str, seed: int, out_dir: Path, config: str, snapshot: int | None = None, deterministic: bool = True
) -> OnlineRL:
    """A training run's snapshot fine-tuned online with the run's replay buffer kept as it was at
    the snapshot, and the run's own updates per pour (``updates_per_pour``): the policy name's
    ``-kept`` form (``causal_agent.policies``), where ``-online`` starts from an empty buffer and
    makes one update per pour.

    Raises:
        FileNotFoundError: no such run or snapshot (``load_policy``).
        ValueError: a chunk of the run without pour records (``training.kept_buffer``).
    """
    from causal_agent.rl.training import Run, trained_with

    policy, state = _load(algo, seed, out_dir, config, deterministic, snapshot)
    # the run as it trained (its state's settings), so its buffer is refilled as it was
    run = Run(
        algo,
        config,
        seed,
        out_dir=out_dir,
        n_envs=int(state.get("n_envs", 1)),
        hyperparameters=trained_with(state),
    )
    return OnlineRL(
        policy,
        gradient_steps=updates_per_pour(run.kwargs()),
        name=f"{policy.name}-kept",
        kept=run,
        kept_steps=int(state["steps"]),
    )
