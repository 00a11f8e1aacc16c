"""Refill a v2 stage's pour caches (``<stage dir>/<world>/pours.jsonl``, not committed) from its
committed sequence files, for a job pinned at a commit from before ``run_sequences`` did it
itself (``pouring_env.adaptation.prefill_pour_cache``): design-v2's 242d619. Run with the job's
own interpreter from its worktree, so the keys are its code's; what is read in is audited as
every cached pour is (every 20th hit simulated again and compared).

Run (``benchmarks/resume_all.sh`` does, before design-v2 resumes):
``python <main>/benchmarks/refill_pour_caches.py benchmarks/results/adaptation/design-v2``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pouring_env.dataset import TrialTask
from pouring_env.evaluation import retry_seed
from pouring_env.params import PourParams
from pouring_env.pour_cache import PourCache
from pouring_env.records import SEED_SCHEME
from pouring_env.worlds import get_world


def refill(stage_dir: Path) -> dict[str, int]:
    """Each world's pours new to its cache. Only the API of the oldest pinned commit is used
    (its ``PourCache`` has no ``add``): ``key`` and the kept-pour table.

    Raises:
        ValueError: a record of another seed scheme.
    """
    added: dict[str, int] = {}
    for world_dir in sorted(p for p in stage_dir.iterdir() if p.is_dir()):
        config = get_world(world_dir.name).config()
        cache = PourCache(world_dir / "pours.jsonl")
        added[world_dir.name] = 0
        for path in sorted(world_dir.glob("*/sequence-*.json")):
            for episode in json.loads(path.read_text())["episodes"]:
                for a in episode["attempts"]:
                    if a["declined"] or a["invalid"]:
                        continue
                    if a.get("seed_scheme", 1) != SEED_SCHEME:
                        raise ValueError(f"{path}: a record of seed scheme {a.get('seed_scheme', 1)}")
                    params = PourParams.from_mapping({k: a[k] for k in ("rc", "fu", "rd")})
                    task = TrialTask(0, params, retry_seed(a["trial"], a["seed"], a["attempt"]), config)
                    key = cache.key(task)
                    if key in cache._known:
                        continue
                    out = {"spilled": bool(a["spilled"]), "rv": a["rv"]}
                    out |= {"spilled_fraction": a["spilled_fraction"], "wall_time_s": a["wall_s"]}
                    cache._add(key, out)
                    added[world_dir.name] += 1
    return added


if __name__ == "__main__":
    for world, n in refill(Path(sys.argv[1])).items():
        print(f"{world}: {n} pours read into its cache")
