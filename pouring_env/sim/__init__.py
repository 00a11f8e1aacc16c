"""The MuJoCo simulation of one pour: the cups' geometry (``geometry``), the scene
(``scene``), its physics settings (``config``), the pour itself (``pour``: ``simulate_pour``,
``run_pour``), how its outcome is read (``outcome``) and rendered (``render``, ``display``).

Nothing is imported here, so ``pouring_env.sim.display`` can be read before MuJoCo is loaded
(``pouring_env`` chooses the OpenGL backend first).
"""
