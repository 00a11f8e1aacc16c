"""Records are tied to the policy that made them (``pouring_env.fingerprint``)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from pouring_env.baselines import RandomRetry
from pouring_env.fingerprint import (
    PolicyChanged,
    check_policies,
    fingerprint,
    forget_policies,
    sidecar_path,
)

RULE = '''
class Nudge:
    """A docstring that may change freely."""

    name = "nudge"

    def __init__(self, step):
        self.step = step
        self.table = __import__("numpy").arange(4.0) * step

    def propose(self, trial, rng):
        return trial.rd + {delta}  # a comment that may change freely
'''


def _load(tmp_path: Path, tag: str, delta: str, doc: str = "") -> type:
    path = tmp_path / f"nudge_{tag}.py"
    path.write_text(RULE.format(delta=delta).replace("A docstring", f"A docstring{doc}"))
    spec = importlib.util.spec_from_file_location(f"nudge_{tag}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module.Nudge


def test_the_rule_and_the_state_count_and_docstrings_do_not(tmp_path: Path) -> None:
    a, same, docs, rule = (
        _load(tmp_path, "a", "0.1"),
        _load(tmp_path, "b", "0.1"),
        _load(tmp_path, "c", "0.1", doc=" (reworded)"),
        _load(tmp_path, "d", "0.2"),
    )
    base = fingerprint(a(0.5))
    assert fingerprint(a(0.5)) == base  # the same policy twice
    assert fingerprint(same(0.5))["source"] == base["source"]
    assert fingerprint(docs(0.5))["source"] == base["source"]  # a docstring is not the rule
    assert fingerprint(rule(0.5))["source"] != base["source"]  # the rule changed
    assert fingerprint(a(0.6))["state"] != base["state"]  # a parameter (and the array it made)


def test_the_packages_agents_carry_a_version_instead_of_their_source() -> None:
    print_ = fingerprint(RandomRetry(("rd",)))
    assert print_["version"] == RandomRetry.version and "source" not in print_
    assert fingerprint(RandomRetry(("rc", "rd")))["state"] != print_["state"]


def test_a_changed_policy_is_refused_and_forgetting_it_starts_fresh(tmp_path: Path) -> None:
    records = tmp_path / "records.jsonl"
    old, new = _load(tmp_path, "old", "0.1"), _load(tmp_path, "new", "0.3")
    check_policies(records, {"nudge": old(0.5)})
    assert sidecar_path(records) == tmp_path / "records.policies.json"
    check_policies(records, {"nudge": old(0.5)})  # the same policy: accepted
    records.write_text(
        json.dumps({"policy": "nudge", "trial": 1}) + "\n" + json.dumps({"policy": "x"}) + "\n"
    )
    with pytest.raises(PolicyChanged, match=r"another policy under the name 'nudge'.*source"):
        check_policies(records, {"nudge": new(0.5)})
    assert forget_policies(records, ["nudge"]) == 1
    assert [json.loads(line)["policy"] for line in records.read_text().splitlines()] == ["x"]
    check_policies(records, {"nudge": new(0.5)})  # a fresh start


def test_records_written_before_fingerprints_are_adopted(tmp_path: Path) -> None:
    records = tmp_path / "records.jsonl"
    records.write_text(json.dumps({"policy": "random"}) + "\n")
    policy = RandomRetry(("rd",), name="random")
    check_policies(records, {"random": policy, "other": RandomRetry(("fu",))}, recorded={"random"})
    stored = json.loads(sidecar_path(records).read_text())
    assert stored["random"]["adopted"] is True and "adopted" not in stored["other"]
    with pytest.raises(PolicyChanged, match="parameters or weights"):
        check_policies(records, {"random": RandomRetry(("rc",), name="random")})


def test_state_hashing_is_stable_across_temporaries() -> None:
    """Objects freed while hashing must not make two fingerprints of one object differ."""

    class Holder:
        def __init__(self) -> None:
            self.parts = [np.arange(3.0), {"a": np.ones(2)}, (1, 2.5, "x")]
            self.nested = {"k": [np.zeros(4) for _ in range(3)]}

    h = Holder()
    assert len({fingerprint(h)["state"] for _ in range(5)}) == 1
