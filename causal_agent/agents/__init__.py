"""The retry agents: the paper's actual-causation agents (``causal``), the planners on the
causal model (``expected_return``: the agent v2), the agent whose model follows its world
(``adaptive``) and the model-based search baselines (``baselines``). Import from the
submodules (each loads torch only when it is imported)."""
