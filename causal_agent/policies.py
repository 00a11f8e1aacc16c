"""Retry policies by name: a registry of typed factories, one per kind, and the parser of the
names the studies and the CLI use.

A name is parsed once, at the edge (``parse_policy_name``), into a ``PolicySpec``; ``build``
turns a spec into a policy and loads only the model that policy uses (none for the model-free
ones, the single NADE model for the v1 agents and the search baselines, the ensemble for the
agent v2, an SB3 checkpoint for RL: the ``rl`` extra).

The grammar, ``kind[-variables][@thresholds][~rows]``:

* ``causal-v2``, ``greedy-v2`` (the agent v2 without the actual-causation restriction: the
  default of ``pouring-spill explain``), ``causal-v2-static``, ``greedy-v2-static`` (without
  learning from the episode's pours); ``@k``: pessimism k; ``~n``: the ensemble fitted on the first
  n training pours;
* ``adaptive-v2`` (greedy-v2 whose model follows its world through the ``observe`` hook: the
  moved mechanisms are tested and corrected, ``causal_agent.agents.adaptive``), ``adaptive-v2-dense``
  (every mechanism corrected: the ablation); ``-d<k>`` after either: the variant ``d<k>`` of
  ``Context.designs`` (a study's design tries; without it, ``AdaptiveAgent``'s defaults);
* ``causal-rd`` / ``-fu`` / ``-rc`` (the paper's per-variable agent), ``causal-auto``,
  ``causal-joint``, ``greedy-joint``; ``@0.05,0.1``: thresholds (a margin first, then the plain
  one); ``~n``: the model fitted on the first n training pours;
* ``blackbox-gbm``, ``blackbox-mlp`` (greedy-v2's planning on a model of P(S | RC, FU, RD)
  that ignores the DAG: gradient boosting or an MLP, ``causal_agent.agents.blackbox``); ``~n``:
  fitted on the first n training pours (default all);
* ``greedy-<vars>``, ``bfs-<vars>`` (search on the shipped model), ``random-<vars>``,
  ``corner-<vars>`` (``<vars>``: ``rc+fu+rd`` or a subset), ``repeat``, ``give-up``;
* ``rl-<algo>[-<config>][-s<seed>][-stochastic][-online|-kept][@pours]``: a training run
  (``causal_agent.rl``: the published ones ship; ``Context.rl_dir`` for others); ``-online``: it
  goes on learning from its sequence's pours (``OnlineRL``, off-policy only: an empty buffer, one
  update per pour); ``-kept``: the same with the run's replay buffer kept and its own updates
  per pour (``causal_agent.rl.kept_online``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Literal

import pandas as pd

from pouring_env.baselines import GiveUp, RandomRetry, RepeatUnchanged, SafeCorner
from pouring_env.params import PARAM_NAMES, ParamName
from pouring_env.task import RetryPolicy

if TYPE_CHECKING:  # torch-backed types, imported by the factories that need them
    from causal_agent.agents.causal import CausalRetryAgent
    from causal_agent.core.ensemble import ModelEnsemble

Kind = Literal[
    "adaptive-v2",
    "adaptive-v2-dense",
    "causal-v2",
    "greedy-v2",
    "causal-v2-static",
    "greedy-v2-static",
    "causal",
    "causal-auto",
    "causal-joint",
    "greedy-joint",
    "greedy",
    "bfs",
    "random",
    "corner",
    "repeat",
    "give-up",
    "rl",
    "blackbox-gbm",
    "blackbox-mlp",
]
BLACKBOX_KINDS: Final = {"blackbox-gbm": "gbm", "blackbox-mlp": "mlp"}
"""greedy-v2's planning on a model that ignores the DAG (``causal_agent.agents.blackbox``) -> its family"""
V2_KINDS: Final = {
    "causal-v2": (True, True),
    "greedy-v2": (False, True),
    "causal-v2-static": (True, False),
    "greedy-v2-static": (False, False),
}
"""agent v2 kinds -> (actual_causation, learn)"""
ADAPTIVE_KINDS: Final = {"adaptive-v2": "sparse", "adaptive-v2-dense": "dense"}
"""greedy-v2 with a model that follows its world (``causal_agent.agents.adaptive``) -> its mode"""
DEFAULT_AGENT: Final = "greedy-v2"
"""The package's default agent (the best row of the published sealed benchmark): the default of
``pouring-spill explain``."""
DEFAULT_MODELS_DIR: Final = Path("runs/models")
"""Where models fitted on a training budget (``~n``) are cached, under the cwd."""


@dataclass(frozen=True, slots=True)
class RLSpec:
    """Which RL run, and how it acts."""

    algo: str
    seed: int = 0
    config: str = "default"
    stochastic: bool = False
    snapshot: int | None = None
    online: bool = False
    kept: bool = False


@dataclass(frozen=True, slots=True)
class PolicySpec:
    """A policy as its name describes it (``parse_policy_name``)."""

    name: str
    kind: Kind
    variables: tuple[ParamName, ...] = ("rd",)
    thresholds: tuple[float, ...] = ()
    rows: int | None = None
    """training pours of its model (None: the shipped model)"""
    pessimism: float = 0.0
    rl: RLSpec | None = None
    design: str | None = None
    """an adaptive agent's design variant (``Context.designs``; None: ``AdaptiveAgent``'s defaults)"""


@dataclass(frozen=True, slots=True)
class Context:
    """Where policies find what they load.

    Args:
        rl_dir: RL training runs (default: the published ones, ``causal_agent.rl.PUBLISHED_DIR``).
        models_dir: Cache of models fitted on a training budget (``~n``); a cached model records
            its pours (``pours_id``) and is refused for a ``train_data`` of other pours.
        train_data: The training dataset those are fitted on: a shipped name (the default
            ``"train"``) means the package's pours whatever the cwd holds (``shipped_dir``), so a
            policy's name means one model everywhere; pass a path of your own for other pours.
        designs: Named ``AdaptiveAgent`` settings that ``adaptive-v2-<design>`` selects (a study's
            variants; none by default).
    """

    rl_dir: Path | None = None
    models_dir: Path = DEFAULT_MODELS_DIR
    train_data: str | Path = "train"
    designs: Mapping[str, Mapping[str, float | str]] | None = None


EXAMPLES: Final = (
    "greedy-v2",
    "causal-v2",
    "greedy-v2-static",
    "causal-v2-static",
    "adaptive-v2",
    "adaptive-v2-dense",
    "causal-rd",
    "causal-auto",
    "causal-joint",
    "greedy-joint",
    "greedy-rc+fu+rd",
    "bfs-rc+fu+rd",
    "random-rc+fu+rd",
    "corner-rc+fu+rd",
    "repeat",
    "give-up",
    "blackbox-gbm~1000",
    "rl-sac-pendulum-s0@2000",
)
"""Names of every kind, for error messages (the grammar: the module docstring)."""


def unknown_name(name: str, why: str) -> ValueError:
    """The error for a name outside the grammar: why, the closest known names, the kinds."""
    import difflib

    close = difflib.get_close_matches(name.partition("@")[0].partition("~")[0], EXAMPLES, n=3, cutoff=0.6)
    hint = f"; did you mean {' or '.join(close)}?" if close else "."
    return ValueError(f"unknown policy {name!r}: {why}{hint} Names look like: {', '.join(EXAMPLES)}")


def _variables(text: str, name: str) -> tuple[ParamName, ...]:
    parts = tuple(text.split("+")) if text else ("rd",)
    bad = [v for v in parts if v not in PARAM_NAMES]
    if bad:
        raise unknown_name(
            name, f"{'+'.join(bad)!r} is not a variable list (variables {list(PARAM_NAMES)}, joined by '+')"
        )
    return parts  # type: ignore[return-value]


def parse_policy_name(name: str) -> PolicySpec:
    """The spec a policy name describes (module docstring).

    Raises:
        ValueError: a name outside the grammar.
    """
    base, _, rows_text = name.partition("~")
    spec, _, at = base.partition("@")
    rows = int(rows_text) if rows_text else None
    if rows is not None and rows < 2:
        raise ValueError(f"training rows must be >= 2 in {name!r}")
    design = None
    head, _, tail = spec.rpartition("-")
    if head in ADAPTIVE_KINDS and tail[:1] == "d" and tail[1:].isdigit():
        spec, design = head, tail
    if spec in ADAPTIVE_KINDS:
        return PolicySpec(
            name,
            spec,  # type: ignore[arg-type]
            PARAM_NAMES,
            rows=rows,
            pessimism=float(at) if at else 0.0,
            design=design,
        )
    if spec in V2_KINDS:
        return PolicySpec(name, spec, PARAM_NAMES, rows=rows, pessimism=float(at) if at else 0.0)  # type: ignore[arg-type]
    if spec in ("repeat", "give-up"):
        return PolicySpec(name, spec)  # type: ignore[arg-type]
    if spec in BLACKBOX_KINDS:
        return PolicySpec(name, spec, PARAM_NAMES, rows=rows)  # type: ignore[arg-type]
    thresholds = tuple(float(t) for t in at.split(",")) if at else ()
    if spec.startswith("rl-"):
        parts = spec.split("-")[1:]
        online = parts[-1] == "online"
        kept = parts[-1] == "kept"
        parts = parts[:-1] if online or kept else parts
        stochastic = parts[-1] == "stochastic"
        parts = parts[:-1] if stochastic else parts
        seeds = [int(x[1:]) for x in parts[1:] if x[:1] == "s" and x[1:].isdigit()]
        configs = [x for x in parts[1:] if not (x[:1] == "s" and x[1:].isdigit())]
        rl = RLSpec(
            parts[0],
            seeds[0] if seeds else 0,
            "-".join(configs) if configs else "default",  # a set's name may hold hyphens
            stochastic,
            int(at) if at else None,
            online,
            kept,
        )
        return PolicySpec(name, "rl", PARAM_NAMES, rl=rl)
    if spec in ("causal-auto", "causal-joint", "greedy-joint"):
        return PolicySpec(name, spec, PARAM_NAMES, thresholds, rows)  # type: ignore[arg-type]
    kind, _, variables = spec.partition("-")
    if kind in ("causal", "greedy", "bfs", "random", "corner"):
        return PolicySpec(name, kind, _variables(variables, name), thresholds, rows)  # type: ignore[arg-type]
    raise unknown_name(name, "it starts with no known kind")


# ---------------------------------------------------------------------- models, loaded on first use
@cache
def _shipped_agent() -> CausalRetryAgent:
    from causal_agent.agents.causal import CausalRetryAgent

    return CausalRetryAgent.load()


@cache
def _shipped_ensemble() -> ModelEnsemble:
    from causal_agent.agents.expected_return import load_shipped_ensemble

    return load_shipped_ensemble()


def training_pours(rows: int, context: Context = Context()) -> pd.DataFrame:
    """The first ``rows`` pours of the training set, by trial index.

    Raises:
        ValueError: ``rows`` outside [2, the training pours].
    """
    from pouring_env.dataset import load_dataset
    from pouring_env.paths import shipped_dir

    df = load_dataset(shipped_dir(context.train_data)).sort_values("trial")
    if not 2 <= rows <= len(df):
        raise ValueError(f"rows must be in [2, {len(df)}] (the training pours), got {rows}")
    return df.head(rows)


def pours_id(data: str | Path) -> dict[str, Any]:
    """What a training dataset's pours are, whatever path names it: the hash of its simulator
    settings, its seed and its size (its manifest), which fix every pour. A cached model records
    it, so that another folder of the same pours (a worktree, a wheel) matches and other pours do
    not."""
    import json

    from pouring_env.paths import MANIFEST, shipped_dir

    manifest = json.loads((shipped_dir(data) / MANIFEST).read_text())
    return {k: manifest[k] for k in ("config_hash", "seed", "n")}


def _fitted_on(context: Context) -> dict[str, Any]:
    """What a cached model records of its training pours: the name it was given and ``pours_id``
    (which ``_check_cached`` compares)."""
    return {"data": str(context.train_data), "pours": pours_id(context.train_data)}


def _check_cached(path: Path, extra: Mapping[str, Any], context: Context) -> None:
    """Refuse a cached model of other pours than ``context.train_data``: a cache's file name
    holds the budget, not the data, so a ``models_dir`` shared between training sets would hand
    one set's model out under the other's name. A cache written before it recorded its pours is
    taken as it is.

    Raises:
        ValueError: the cache records other pours.
    """
    if "pours" not in extra:
        return
    ours = pours_id(context.train_data)
    if dict(extra["pours"]) != ours:
        raise ValueError(
            f"{path} was fitted on other pours ({extra.get('data')}: {dict(extra['pours'])}) than "
            f"train_data={context.train_data!s} ({ours}): give a Context of "
            "other pours its own models_dir"
        )


def budget_agent(rows: int, context: Context = Context()) -> CausalRetryAgent:
    """The causal agent refitted on the first ``rows`` pours of the training set (by trial index;
    seed 0, the paper's DAG), cached in ``context.models_dir``.

    Raises:
        ValueError: ``rows`` outside [2, the training pours].
    """
    from causal_agent.agents.causal import CausalRetryAgent
    from causal_agent.core.model import CausalModel

    path = context.models_dir / f"pouring_nade_{rows}rows.pt"
    if not path.exists():
        model = CausalRetryAgent.fit(training_pours(rows, context), seed=0).model
        assert isinstance(model, CausalModel)
        path.parent.mkdir(parents=True, exist_ok=True)
        model.save(path, extra={**_fitted_on(context), "rows": rows, "dag": "paper", "seed": 0})
    agent = CausalRetryAgent.load(path)
    _check_cached(path, getattr(agent.model, "extra", {}), context)
    return agent


def budget_ensemble(rows: int, context: Context = Context(), members: int = 8) -> ModelEnsemble:
    """The agent v2's ensemble fitted on the first ``rows`` training pours (seed 0, the paper's
    DAG, with its spill table), cached in ``context.models_dir``.

    Raises:
        ValueError: ``rows`` outside [2, the training pours].
    """
    from causal_agent.agents.expected_return import SpillTable
    from causal_agent.core.ensemble import ModelEnsemble
    from causal_agent.pouring import POURING_VARIABLES, paper_dag, to_model_frame

    path = context.models_dir / f"pouring_ensemble_{rows}rows.pt"
    if not path.exists():
        frame = to_model_frame(training_pours(rows, context))
        ensemble = ModelEnsemble.fit(paper_dag(), POURING_VARIABLES, frame, members=members, seed=0)
        SpillTable.compute(ensemble).store(ensemble)
        path.parent.mkdir(parents=True, exist_ok=True)
        ensemble.save(path, extra={**_fitted_on(context), "dag": "paper"})
    loaded = ModelEnsemble.load(path, POURING_VARIABLES)
    _check_cached(path, loaded.extra, context)
    return loaded


def _agent(spec: PolicySpec, context: Context) -> tuple[CausalRetryAgent, float]:
    """The v1 agent at the spec's budget and threshold."""
    from causal_agent.agents.causal import CausalRetryAgent

    agent = budget_agent(spec.rows, context) if spec.rows else _shipped_agent()
    threshold = spec.thresholds[-1] if spec.thresholds else agent.threshold
    return CausalRetryAgent(agent.model, threshold=threshold), threshold


# ---------------------------------------------------------------------- factories, one per kind
def _v2(spec: PolicySpec, context: Context) -> RetryPolicy:
    from causal_agent.agents.expected_return import ExpectedReturnAgent

    ac, learn = V2_KINDS[spec.kind]
    ensemble = budget_ensemble(spec.rows, context) if spec.rows else _shipped_ensemble()
    return ExpectedReturnAgent(
        ensemble, actual_causation=ac, learn=learn, pessimism=spec.pessimism, name=spec.name
    )


def blackbox_model(family: str, rows: int | None, context: Context = Context()) -> Any:
    """The black-box ensemble of ``family`` fitted on the first ``rows`` training pours (None:
    all of them), as the causal ensemble at that budget is (seed 0, 8 members), cached in
    ``context.models_dir``."""
    from causal_agent.agents.blackbox import BlackBoxEnsemble
    from pouring_env.dataset import load_dataset
    from pouring_env.paths import shipped_dir

    n = rows if rows is not None else len(load_dataset(shipped_dir(context.train_data)))
    path = context.models_dir / f"blackbox_{family}_{n}rows.pt"
    if path.exists():
        cached = BlackBoxEnsemble.load(path)
        _check_cached(path, cached.extra, context)
        return cached
    model = BlackBoxEnsemble(family, members=8, seed=0).fit(training_pours(n, context))  # type: ignore[arg-type]
    model.extra.update(_fitted_on(context))
    model.save(path)
    return model


def _blackbox(spec: PolicySpec, context: Context) -> RetryPolicy:
    from causal_agent.agents.blackbox import BlackBoxPlanner

    return BlackBoxPlanner(blackbox_model(BLACKBOX_KINDS[spec.kind], spec.rows, context), name=spec.name)


def _adaptive(spec: PolicySpec, context: Context) -> RetryPolicy:
    from causal_agent.agents.adaptive import AdaptiveAgent

    ensemble = budget_ensemble(spec.rows, context) if spec.rows else _shipped_ensemble()
    mode = ADAPTIVE_KINDS[spec.kind]
    designs = context.designs or {}
    if spec.design is not None and spec.design not in designs:
        raise ValueError(
            f"unknown design {spec.design!r} in {spec.name!r}: the context names {sorted(designs) or 'none'} "
            "(Context(designs=...))"
        )
    settings = designs[spec.design] if spec.design else {}
    return AdaptiveAgent(ensemble, mode=mode, name=spec.name, pessimism=spec.pessimism, **settings)  # type: ignore[arg-type]


def _causal(spec: PolicySpec, context: Context) -> RetryPolicy:
    from causal_agent.agents.causal import CausalRetryAgent

    agent, threshold = _agent(spec, context)
    return CausalRetryAgent(agent.model, variables=spec.variables, threshold=threshold, name=spec.name)


def _auto(spec: PolicySpec, context: Context) -> RetryPolicy:
    from causal_agent.agents.causal import AutoCausal

    agent, _ = _agent(spec, context)
    return AutoCausal(agent, name=spec.name, thresholds=spec.thresholds or (agent.threshold,))


def _joint(spec: PolicySpec, context: Context) -> RetryPolicy:
    from causal_agent.agents.causal import JointCausal

    agent, _ = _agent(spec, context)
    return JointCausal(agent, name=spec.name, thresholds=spec.thresholds or (agent.threshold,))


def _greedy_joint(spec: PolicySpec, context: Context) -> RetryPolicy:
    from causal_agent.agents.baselines import JointGreedy

    agent, _ = _agent(spec, context)
    return JointGreedy(agent, name=spec.name, thresholds=spec.thresholds or (agent.threshold,))


def _greedy(spec: PolicySpec, context: Context) -> RetryPolicy:
    from causal_agent.agents.baselines import PredictiveGreedy

    agent, threshold = _agent(spec, context)
    return PredictiveGreedy(agent, spec.variables, threshold=threshold, name=spec.name)


def _bfs(spec: PolicySpec, context: Context) -> RetryPolicy:
    from causal_agent.agents.baselines import BreadthFirstSearch

    agent, threshold = _agent(spec, context)
    return BreadthFirstSearch(agent, spec.variables, threshold=threshold, name=spec.name)


def _rl(spec: PolicySpec, context: Context) -> RetryPolicy:
    from causal_agent.rl import PUBLISHED_DIR, load_policy

    assert spec.rl is not None
    r = spec.rl
    if r.kept:
        from causal_agent.rl import kept_online

        return kept_online(
            r.algo, r.seed, context.rl_dir or PUBLISHED_DIR, r.config, r.snapshot, not r.stochastic
        )
    policy = load_policy(
        r.algo,
        r.seed,
        context.rl_dir or PUBLISHED_DIR,
        config=r.config,
        deterministic=not r.stochastic,
        snapshot=r.snapshot,
    )
    if r.online:
        from causal_agent.rl import OnlineRL

        return OnlineRL(policy)
    return policy


Factory = Callable[[PolicySpec, Context], RetryPolicy]
FACTORIES: Final[dict[str, Factory]] = {
    **dict.fromkeys(V2_KINDS, _v2),
    **dict.fromkeys(ADAPTIVE_KINDS, _adaptive),
    **dict.fromkeys(BLACKBOX_KINDS, _blackbox),
    "causal": _causal,
    "causal-auto": _auto,
    "causal-joint": _joint,
    "greedy-joint": _greedy_joint,
    "greedy": _greedy,
    "bfs": _bfs,
    "random": lambda spec, _: RandomRetry(spec.variables, name=spec.name),
    "corner": lambda spec, _: SafeCorner(spec.variables, name=spec.name),
    "repeat": lambda spec, _: RepeatUnchanged(spec.name),
    "give-up": lambda spec, _: GiveUp(spec.name),
    "rl": _rl,
}


def build(spec: PolicySpec, context: Context = Context()) -> RetryPolicy:
    """The policy a spec describes, loading only the model it uses."""
    return FACTORIES[spec.kind](spec, context)


def make_policy(name: str, context: Context = Context()) -> RetryPolicy:
    """The policy a name describes (module docstring). An RL run's policy is named with its
    training pours (``rl-sac-s0-10210p``), the others by ``name``.

    Raises:
        ValueError: an unknown name.
    """
    return build(parse_policy_name(name), context)
