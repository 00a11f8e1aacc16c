"""A probabilistic causal model: a DAG plus one learned mechanism per node (DoWhy-gcm style).

Interventional queries are answered by ancestral sampling in topological order with Monte
Carlo, vectorized over a batch of intervention values: ``do`` values may be scalars or arrays of
one common length B, and every query returns B results without a Python loop over values. For a
binary target the Bernoulli probability is averaged over the sampled parents (Rao-Blackwellized,
lower variance than averaging sampled 0/1 outcomes).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import os
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import networkx as nx
import numpy as np
import pandas as pd
import torch

from causal_agent.core.mechanisms import Family, FitReport, Mechanism, TrainConfig, fit_mechanism
from causal_agent.core.variables import Variable

FORMAT = "pouring-spill-causal-model/1"


class ModelFileError(RuntimeError):
    """A saved model that is corrupt or does not match what the caller expects."""


def _package_version() -> str:
    """The installed distribution's version (recorded in saved models, never checked)."""
    try:
        return version("pouring-spill")
    except PackageNotFoundError:  # running from a source tree that was not installed
        return "unknown"


@runtime_checkable
class QueryModel(Protocol):
    """What interventional queries and the actual-causation analysis read of a model: a
    ``CausalModel``, or the mean of an ensemble's members (``ModelEnsemble.mean_model``)."""

    @property
    def dag(self) -> nx.DiGraph: ...

    @property
    def variables(self) -> Mapping[str, Variable]: ...

    @property
    def order(self) -> list[str]: ...

    def prob(self, target: str, do: Mapping[str, Any], n_mc: int = 500, seed: int = 0) -> np.ndarray: ...

    def extrapolation(self, do: Mapping[str, Any]) -> dict[str, bool]: ...


class CausalModel:
    """DAG + mechanisms.

    Args:
        dag: The causal graph over variable names.
        variables: Every node's ``Variable`` (kind and range).
        families: Per-node distribution family; default gaussian for continuous nodes and
            bernoulli for binary ones.
        config: Network and training settings.
    """

    def __init__(
        self,
        dag: nx.DiGraph,
        variables: Mapping[str, Variable],
        families: Mapping[str, Family] | None = None,
        config: TrainConfig | None = None,
    ) -> None:
        if not nx.is_directed_acyclic_graph(dag):
            raise ValueError("dag must be acyclic")
        missing = set(dag.nodes) - set(variables)
        if missing:
            raise ValueError(f"no Variable given for nodes {sorted(missing)}")
        self.dag = nx.DiGraph(dag)
        self.variables = {n: variables[n] for n in dag.nodes}
        self.config = config or TrainConfig()
        fam: dict[str, Family] = {
            n: ("bernoulli" if v.kind == "binary" else "gaussian") for n, v in self.variables.items()
        }
        fam.update(families or {})
        self.families = fam
        self.order = list(nx.lexicographical_topological_sort(self.dag))
        self.parents = {n: sorted(self.dag.predecessors(n), key=self.order.index) for n in self.order}
        self.mechanisms = {
            n: Mechanism(self.variables[n], [self.variables[p] for p in self.parents[n]], fam[n], self.config)
            for n in self.order
        }
        self.support = {n: (v.low, v.high) for n, v in self.variables.items()}
        self.reports: dict[str, FitReport] = {}
        self.extra: dict[str, Any] = {}

    # ------------------------------------------------------------------ fitting
    def fit(self, data: pd.DataFrame, seed: int = 0) -> CausalModel:
        """Fit every mechanism by maximum likelihood on ``data`` (columns named as the nodes)."""
        missing = set(self.order) - set(data.columns)
        if missing:
            raise ValueError(f"data lacks columns {sorted(missing)}; it has {list(data.columns)}")
        arr = {n: data[n].to_numpy(dtype=np.float32) for n in self.order}
        for n, v in self.variables.items():
            if np.isnan(arr[n]).any():
                raise ValueError(f"column {n} contains NaN")
            if v.kind == "binary" and not np.isin(arr[n], (0.0, 1.0)).all():
                raise ValueError(f"binary column {n} must hold only 0 and 1")
        self.support = {n: (float(arr[n].min()), float(arr[n].max())) for n in self.order}
        with torch.random.fork_rng(devices=[]):  # network init is seeded without touching global state
            for k, n in enumerate(self.order):
                torch.manual_seed(seed * 1000 + k)
                for layer in self.mechanisms[n].net:  # (re-)initialize from the seed
                    if isinstance(layer, torch.nn.Linear):
                        layer.reset_parameters()
                gen = torch.Generator().manual_seed(seed * 1000 + k)
                parents = (
                    np.stack([arr[p] for p in self.parents[n]], axis=1)
                    if self.parents[n]
                    else np.zeros((len(data), 0))
                )
                self.reports[n] = fit_mechanism(self.mechanisms[n], arr[n], parents, self.config, gen)
        for m in self.mechanisms.values():
            m.eval()
        return self

    # ------------------------------------------------------------------ queries
    def _batch(self, do: Mapping[str, Any]) -> tuple[dict[str, torch.Tensor], int]:
        values: dict[str, torch.Tensor] = {}
        sizes = set()
        for name, value in do.items():
            if name not in self.variables:
                raise ValueError(f"unknown variable {name!r}; variables are {list(self.variables)}")
            t = torch.as_tensor(np.asarray(value, dtype=np.float32)).reshape(-1)
            v = self.variables[name]
            if torch.isnan(t).any():
                raise ValueError(f"do({name}) contains NaN; valid range [{v.low}, {v.high}]")
            if (t < v.low - 1e-6).any() or (t > v.high + 1e-6).any():
                raise ValueError(f"do({name}) outside its valid range [{v.low}, {v.high}]")
            values[name] = t
            if t.numel() > 1:
                sizes.add(t.numel())
        if len(sizes) > 1:
            raise ValueError(
                f"do values must be scalars or arrays of one common length, got lengths {sorted(sizes)}"
            )
        return values, (sizes.pop() if sizes else 1)

    def extrapolation(self, do: Mapping[str, Any]) -> dict[str, bool]:
        """Per intervened variable: whether any value lies outside the training data's range."""
        out = {}
        for name, value in do.items():
            lo, hi = self.support[name]
            arr = np.asarray(value, dtype=float)
            out[name] = bool(((arr < lo) | (arr > hi)).any())
        return out

    @torch.inference_mode()
    def sample(
        self, n: int, do: Mapping[str, Any] | None = None, seed: int = 0, nodes: list[str] | None = None
    ) -> dict[str, torch.Tensor]:
        """Ancestral samples under ``do``: tensors of shape (B, n) for every node (or ``nodes``
        and their ancestors)."""
        values, batch = self._batch(do or {})
        gen = torch.Generator().manual_seed(seed)
        needed = set(self.order)
        if nodes is not None:
            needed = set(nodes).union(*(nx.ancestors(self.dag, x) for x in nodes))
        out: dict[str, torch.Tensor] = {}
        for node in self.order:
            if node not in needed:
                continue
            if node in values:
                out[node] = values[node].reshape(-1, 1).expand(batch, n)
                continue
            parents = self.parents[node]
            if not parents:
                x = torch.zeros(batch, 1, 0)
            elif all(p in values for p in parents):  # parents fixed: run the network once per row
                x = torch.stack([values[p].reshape(-1, 1).expand(batch, 1) for p in parents], -1)
            else:
                x = torch.stack([out[p] for p in parents], -1)
            out[node] = self.mechanisms[node].sample(x, gen, n)
        return out

    @torch.inference_mode()
    def prob(
        self, target: str, do: Mapping[str, Any] | None = None, n_mc: int = 1000, seed: int = 0
    ) -> np.ndarray:
        """P(target = 1 | do(...)) for a binary target, shape (B,)."""
        if target not in self.variables or self.variables[target].kind != "binary":
            raise ValueError(f"target must be a binary variable, got {target!r}")
        do = dict(do or {})
        if target in do:
            raise ValueError(f"cannot intervene on the target {target!r}")
        parents = self.parents[target]
        values, batch = self._batch(do)
        if all(p in values for p in parents):  # no sampling needed
            x = torch.stack([values[p].expand(batch) for p in parents], -1)
            return self.mechanisms[target].prob_one(x).numpy().astype(float)
        samples = self.sample(n_mc, do, seed, nodes=parents)
        x = torch.stack([samples[p] for p in parents], -1)
        return self.mechanisms[target].prob_one(x).mean(-1).numpy().astype(float)

    @torch.inference_mode()
    def log_likelihood(self, data: pd.DataFrame) -> dict[str, float]:
        """Mean log-likelihood per row of each node's mechanism on ``data``."""
        out = {}
        for n in self.order:
            y = torch.as_tensor(data[n].to_numpy(dtype=np.float32))
            cols = [data[p].to_numpy(dtype=np.float32) for p in self.parents[n]]
            x = torch.as_tensor(np.stack(cols, 1)) if cols else torch.zeros(len(data), 0)
            out[n] = float(self.mechanisms[n].log_prob(y, x).mean())
        return out

    @torch.inference_mode()
    def log_prob_rows(self, values: Mapping[str, Any], nodes: list[str] | None = None) -> np.ndarray:
        """Per row, the summed log-likelihood of ``nodes`` (default: all) given their parents,
        with every node and parent value in ``values`` (arrays of one length). Leaving the
        intervened nodes out of ``nodes`` gives the likelihood of an observation under ``do``."""
        nodes = list(self.order) if nodes is None else list(nodes)
        needed = set(nodes).union(*(self.parents[n] for n in nodes))
        missing = needed - set(values)
        if missing:
            raise ValueError(f"values missing for {sorted(missing)}")
        cols = {n: torch.as_tensor(np.asarray(values[n], dtype=np.float32)).reshape(-1) for n in needed}
        total = torch.zeros(len(next(iter(cols.values()))) if cols else 0)
        for n in nodes:
            x = (
                torch.stack([cols[p] for p in self.parents[n]], -1)
                if self.parents[n]
                else torch.zeros(len(cols[n]), 0)
            )
            total = total + self.mechanisms[n].log_prob(cols[n], x)
        return total.numpy().astype(float)

    # ------------------------------------------------------------------ files
    def to_payload(self, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Weights and metadata (variables, ranges, DAG, families, version) as one dict of plain
        values, the content of a saved file."""
        state = {n: {k: v.clone() for k, v in m.state_dict().items()} for n, m in self.mechanisms.items()}
        buf = io.BytesIO()
        torch.save(state, buf)
        return {
            "format": FORMAT,
            "package_version": _package_version(),
            "variables": [dataclasses.asdict(v) for v in self.variables.values()],
            "edges": [list(e) for e in self.dag.edges],
            "families": dict(self.families),
            "config": dataclasses.asdict(self.config),
            "support": {k: list(v) for k, v in self.support.items()},
            "state": buf.getvalue(),
            "state_sha256": hashlib.sha256(buf.getvalue()).hexdigest(),
            "extra": dict(extra if extra is not None else self.extra),
        }

    def save(self, path: str | Path, extra: Mapping[str, Any] | None = None) -> Path:
        """Save weights and metadata (variables, ranges, DAG, families, version) to one file."""
        return save_payload(self.to_payload(extra), path)

    @classmethod
    def from_payload(
        cls,
        payload: Any,
        expect_variables: Mapping[str, Variable] | None = None,
        source: str = "the payload",
    ) -> CausalModel:
        """The model saved in ``payload`` (``to_payload``).

        Raises:
            ModelFileError: of another format, corrupt, or its variables differ from
                ``expect_variables``.
        """
        if not isinstance(payload, dict) or payload.get("format") != FORMAT:
            raise ModelFileError(f"{source} is not a {FORMAT} file")
        if hashlib.sha256(payload["state"]).hexdigest() != payload["state_sha256"]:
            raise ModelFileError(f"{source} is corrupt: weights checksum mismatch")
        variables = {v["name"]: Variable(**v) for v in payload["variables"]}
        if expect_variables is not None and variables != dict(expect_variables):
            raise ModelFileError(
                f"{source} was fitted for variables {variables}, expected {dict(expect_variables)}"
            )
        dag = nx.DiGraph()
        dag.add_nodes_from(variables)
        dag.add_edges_from(tuple(e) for e in payload["edges"])
        config: dict[str, Any] = dict(payload["config"])
        config["hidden"] = tuple(config["hidden"])
        model = cls(dag, variables, payload["families"], TrainConfig(**config))
        state = torch.load(io.BytesIO(payload["state"]), weights_only=True)
        for n, m in model.mechanisms.items():
            m.load_state_dict(state[n])
            m.eval()
        model.support = {k: (float(a), float(b)) for k, (a, b) in payload["support"].items()}
        model.extra = payload.get("extra", {})
        return model

    @classmethod
    def load(cls, path: str | Path, expect_variables: Mapping[str, Variable] | None = None) -> CausalModel:
        """Load a saved model.

        Raises:
            ModelFileError: missing, corrupt or of another format, or its variables differ from
                ``expect_variables``.
        """
        return cls.from_payload(load_payload(path), expect_variables, source=str(path))


def save_payload(payload: Mapping[str, Any], path: str | Path) -> Path:
    """Write a payload atomically (a temporary file, synced, renamed into place: a kill leaves the
    old file or the new one; as ``pouring_env.provenance.atomic_write``, which the causal core may
    not import)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(dict(payload), tmp)
    with tmp.open("rb") as f:
        os.fsync(f.fileno())
    tmp.replace(path)
    return path


def load_payload(path: str | Path) -> Any:
    """A saved payload (plain values only: ``weights_only``), or ModelFileError naming the file."""
    path = Path(path)
    try:
        return torch.load(path, weights_only=True)
    except FileNotFoundError as err:
        raise ModelFileError(f"no model file at {path}") from err
    except Exception as err:
        raise ModelFileError(f"{path} is not a readable model file ({type(err).__name__}: {err})") from err
