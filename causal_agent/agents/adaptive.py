"""The agent v2 that follows the world it acts in: between episodes it tests which mechanisms
of its model moved (``causal_agent.core.shift``) and corrects only those (sparse mechanism
shift), through the ``observe`` hook of ``pouring_env.adaptation``.

What it learns from: the retries of its episodes, never their first pours. A first pour is shown
only because it spilled, so its S is selected, and through S (a child of RV) so is its RV given
RC and FU: fitting either mechanism on first pours as if they were random samples would bias it
towards spilling. A retry is poured whatever its outcome; its parameters were chosen from the
earlier outcomes, which a likelihood conditional on the parameters allows.

Modes:

* ``sparse``: each of RV and S is tested at the start of an episode once the retries seen have
  grown by half since the last test (likelihood ratio of an offset against none, p < ``alpha``
  in the median member); the nodes found moved are corrected on all the retries so far, the
  others stay as shipped.
* ``dense``: every non-root node is corrected, tested or not (the ablation: "refit everything
  on the new pours", warm-started from the shipped networks, the only form a few dozen pours
  can support).

A correction is, by default, the node's whole network fine-tuned on the retries with a pull
towards its shipped weights (``core.shift.fine_tune``); the alternative, an affine offset of
its location or logit, is the cheaper family the design started from. The defaults are the
design frozen after the adaptation study's design sequences (fine-tuning, penalty 0.1, a test
at an episode's start once the retries have grown by half: after about 3, 5, 8, 12, 18, 27 and
41 retries).

The planner is ``ExpectedReturnAgent`` (greedy-v2's settings by default) on the corrected
ensemble, its spill table recomputed when the correction changes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np

from causal_agent.agents.expected_return import ExpectedReturnAgent, SpillTable
from causal_agent.core.ensemble import ModelEnsemble
from causal_agent.core.model import CausalModel
from causal_agent.core.shift import (
    ensemble_shift_test,
    fine_tuned_model,
    selection_fine_tuned_model,
    shift_test,
    shifted_model,
    two_sample_shift_test,
)
from pouring_env.adaptation import PourObservation
from pouring_env.params import RV_MAX
from pouring_env.task import FailedTrial, PolicyInfo, Proposal

Mode = Literal["sparse", "dense"]
TestKind = Literal["lr", "ensemble"]
Schedule = Literal["episode", "retry"]
Correction = Literal["offset", "finetune"]
FirstPours = Literal["discard", "conditional"]
NODES = ("RV", "S")
"""The mechanisms that can move (RC, FU, RD are set by the agent: their mechanisms are never used)."""
ALPHA = 0.01
"""The test's level (``AdaptiveAgent``'s default)."""
L2 = 0.1
"""The offsets' penalty (``AdaptiveAgent``'s default), chosen on the design sequences' retries:
fitted on them, 0.1 gave a lower Brier of P(S | do) on the world's 1,000 val-like pours than 1.0
at every retry count tried in both kept worlds, and was steadier than 0.01 (the adaptation
study's design diagnostics)."""


def pour_rows(
    rc: Sequence[float],
    fu: Sequence[float],
    rd: Sequence[float],
    rv: Sequence[float],
    spilled: Sequence[bool],
) -> dict[str, np.ndarray]:
    """Pours as the model's rows (RV clipped to the model's range, as in the training data)."""
    return {
        "RC": np.asarray(rc, dtype=float),
        "FU": np.asarray(fu, dtype=float),
        "RD": np.asarray(rd, dtype=float),
        "RV": np.clip(np.asarray(rv, dtype=float), 0.0, RV_MAX),
        "S": np.asarray(spilled, dtype=float),
    }


def mechanism_tests(
    ensemble: ModelEnsemble,
    rows: Mapping[str, np.ndarray],
    l2: float = 1.0,
    reference: Mapping[str, np.ndarray] | None = None,
    test: TestKind = "lr",
) -> dict[str, float]:
    """Each of ``NODES``' shift test on ``rows``, the median p-value over the ensemble's members:
    ``shift_test`` (``test="lr"``, each member's likelihood ratio against chi-squared), or
    ``ensemble_shift_test`` (``test="ensemble"``: each member's statistic against its spread
    over the other members), or with ``reference`` rows ``two_sample_shift_test`` against them
    (the reference the agent's verdicts are checked against)."""
    if test not in ("lr", "ensemble"):
        raise ValueError(f"test must be 'lr' or 'ensemble', got {test!r}")
    if test == "ensemble" and reference is None:
        return {node: ensemble_shift_test(ensemble.members, node, rows, l2).p_value for node in NODES}

    def p(m: CausalModel, node: str) -> float:
        if reference is None:
            return shift_test(m, node, rows, l2).p_value
        return two_sample_shift_test(m, node, rows, reference, l2).p_value

    return {node: float(np.median([p(m, node) for m in ensemble.members])) for node in NODES}


def _keep(rows: dict[str, list[float]], pour: PourObservation) -> None:
    """Append ``pour`` to ``rows`` as the model's row (``pour_rows``)."""
    p = pour.params
    for node, value in pour_rows([p.rc], [p.fu], [p.rd], [pour.rv], [pour.spilled]).items():
        rows[node].append(float(value[0]))


def _check_correction(correction: str) -> None:
    if correction not in ("offset", "finetune"):
        raise ValueError(f"correction must be 'offset' or 'finetune', got {correction!r}")


def corrected_ensemble(
    ensemble: ModelEnsemble,
    nodes: Sequence[str],
    rows: Mapping[str, np.ndarray],
    correction: Correction,
    l2: float = L2,
    l2sp: float = 3.0,
    first: Mapping[str, np.ndarray] | None = None,
) -> ModelEnsemble:
    """``ensemble`` with every member's ``nodes`` corrected on ``rows`` (``AdaptiveAgent``'s
    correction: an ``offset`` with penalty ``l2``, or ``finetune`` with pull ``l2sp``); with
    ``first`` (the episodes' first pours, shown because they spilled), RV's fine-tuning also
    learns from them, their selection modelled through S (``core.shift.selection_fine_tuned_model``).
    Its spill table dropped, since it no longer holds."""
    _check_correction(correction)
    if first is not None and correction != "finetune":
        raise ValueError(f"first pours are modelled with correction='finetune' only, got {correction!r}")

    def fix(m: CausalModel) -> CausalModel:
        if correction == "offset":
            return shifted_model(m, list(nodes), rows, l2)
        if first is not None:
            return selection_fine_tuned_model(m, list(nodes), rows, first, "S", l2sp)
        return fine_tuned_model(m, list(nodes), rows, l2sp)

    members = [fix(m) for m in ensemble.members]
    return ModelEnsemble(members, {k: v for k, v in ensemble.extra.items() if k != "spill_table"})


class AdaptiveAgent:
    """``ExpectedReturnAgent`` with a model that follows its world (module docstring).

    Args:
        ensemble: The shipped (or any fitted) ensemble to start from.
        mode: ``sparse`` (test, then correct the moved nodes) or ``dense`` (correct all).
        alpha: Test level of ``sparse``.
        min_rows: Retries needed before the first test.
        l2: Penalty of the offsets.
        correction: How a moved node is corrected: an ``offset`` of its location or logit
            (``l2`` its penalty), or its whole network fine-tuned towards the retries
            (``finetune``, ``l2sp`` its pull towards the shipped weights). The test is the
            offset's likelihood ratio either way.
        l2sp: The fine-tuning's penalty.
        schedule: When to test and correct: at an episode's first pour (``episode``), or after
            any retry too (``retry``), so that a retry that spilled where the model expected
            none can change the episode's next retry.
        growth: Test and refit only when the retries seen have grown by this factor since the
            last time (1.5: after about 3, 5, 8, 12, 18, 27 and 41 retries): the spill table of a
            corrected ensemble costs about 10 s on one core, too much for every episode.
        points, n_mc: The spill table's grid and Monte Carlo draws (RV is nearly deterministic
            given RC and FU, so 100 draws carry little noise).
        test: ``lr`` (each member's likelihood ratio against chi-squared, the median p) or
            ``ensemble`` (against the ensemble's own spread, ``core.shift.ensemble_shift_test``:
            the misfit the members share with each other does not alarm).
        first_pours: ``discard`` (the default: a first pour is selected by its spill, so it is
            not a sample of the world) or ``conditional``: RV's correction also learns from the
            first pours, with the likelihood conditioned on their spill (``correction`` must be
            ``finetune``); the test still reads the retries only.
        name: Policy name.
        **agent: Settings of the planner (``ExpectedReturnAgent``; default greedy-v2's).
    """

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""
    test: TestKind = "lr"
    """The shift test (``__init__``'s ``test``)."""
    first_pours: FirstPours = "discard"
    """What the first pours teach (``__init__``'s ``first_pours``)."""

    def __init__(
        self,
        ensemble: ModelEnsemble,
        mode: Mode = "sparse",
        alpha: float = ALPHA,
        min_rows: int = 3,
        l2: float = L2,
        correction: Correction = "finetune",
        l2sp: float = 3.0,
        schedule: Schedule = "episode",
        growth: float = 1.5,
        points: int = 25,
        n_mc: int = 100,
        name: str | None = None,
        test: TestKind = "lr",
        first_pours: FirstPours = "discard",
        **agent: Any,
    ) -> None:
        if mode not in ("sparse", "dense"):
            raise ValueError(f"mode must be 'sparse' or 'dense', got {mode!r}")
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1), got {alpha}")
        self.base = ensemble
        self.mode: Mode = mode
        if schedule not in ("episode", "retry"):
            raise ValueError(f"schedule must be 'episode' or 'retry', got {schedule!r}")
        _check_correction(correction)
        if l2 < 0.0 or l2sp < 0.0:
            raise ValueError(f"l2 and l2sp must be >= 0, got {l2} and {l2sp}")
        if growth < 1.0:
            raise ValueError(f"growth must be >= 1, got {growth}")
        if test not in ("lr", "ensemble"):
            raise ValueError(f"test must be 'lr' or 'ensemble', got {test!r}")
        if test != type(self).test:
            # set only where it differs from the class's default, so the state fingerprint of an
            # agent with the likelihood-ratio test (``pouring_env.fingerprint``: its __dict__) is
            # what it was before the option existed and its records still pair with it
            self.test = test
        if first_pours not in ("discard", "conditional"):
            raise ValueError(f"first_pours must be 'discard' or 'conditional', got {first_pours!r}")
        if first_pours == "conditional":
            if correction != "finetune":
                raise ValueError("first_pours='conditional' needs correction='finetune'")
            self.first_pours = first_pours  # likewise: set only where it is not the default
            self.first: dict[str, list[float]] = {n: [] for n in ("RC", "FU", "RD", "RV", "S")}
        self.alpha, self.min_rows, self.l2, self.growth = alpha, min_rows, l2, growth
        self.schedule: Schedule = schedule
        self.correction: Correction = correction
        self.l2sp = l2sp
        self.points, self.n_mc = points, n_mc
        self.agent_kwargs = {"actual_causation": False, **agent}
        self.name = name or f"adaptive-{mode}"
        self.planner = ExpectedReturnAgent(ensemble, name=self.name, **self.agent_kwargs)
        self.info = PolicyInfo(training_pours=self.planner.info.training_pours)
        self.rows: dict[str, list[float]] = {n: [] for n in ("RC", "FU", "RD", "RV", "S")}
        self.moved: tuple[str, ...] = ()
        self.history: list[dict[str, Any]] = []
        self._fitted_rows = 0

    # ------------------------------------------------------------------ the hook
    def observe(self, pour: PourObservation) -> None:
        """Keep a retry's pour; at an episode's first pour (and, on the ``retry`` schedule, after
        a retry), update the model from the retries."""
        if pour.selected:
            if self.first_pours == "conditional":
                _keep(self.first, pour)
            self.update(episode=pour.episode)
            return
        _keep(self.rows, pour)
        if self.schedule == "retry":
            self.update(episode=pour.episode)

    def update(self, episode: int = -1) -> None:
        """Test and correct from the retries seen so far (nothing new: nothing to do)."""
        n = len(self.rows["S"])
        if n < self.min_rows or n == self._fitted_rows or n < self.growth * self._fitted_rows:
            return
        rows = {k: np.asarray(v) for k, v in self.rows.items()}
        tests = mechanism_tests(self.base, rows, self.l2, test=self.test)
        moved = tuple(NODES) if self.mode == "dense" else tuple(n for n in NODES if tests[n] < self.alpha)
        self.history.append({"episode": episode, "retries": n, "p_values": tests, "moved": list(moved)})
        self._fitted_rows = n
        if not moved and not self.moved:
            return  # nothing moved, nothing was corrected: the planner stays the shipped one
        self.moved = moved
        if not moved:
            self.planner = ExpectedReturnAgent(self.base, name=self.name, **self.agent_kwargs)
            return
        first = None
        if self.first_pours == "conditional":
            first = {k: np.asarray(v) for k, v in self.first.items()}
        ensemble = corrected_ensemble(self.base, moved, rows, self.correction, self.l2, self.l2sp, first)
        table = SpillTable.compute(ensemble, self.points, self.n_mc)
        self.planner = ExpectedReturnAgent(ensemble, table=table, name=self.name, **self.agent_kwargs)

    # ------------------------------------------------------------------ RetryPolicy
    def propose(self, trial: FailedTrial, rng: np.random.Generator | None = None) -> Proposal:
        prop = self.planner.propose(trial, rng)
        moved = "+".join(self.moved) or "none"
        return Proposal(
            prop.params, prop.changed, f"{prop.reason}; moved: {moved}", prop.predicted_spill, prop.details
        )
