import os

# Headless rendering (see README): must be set before mujoco is imported.
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
if "PYTEST_XDIST_WORKER" in os.environ:  # `-n 2`: one process per core, so one thread each
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # read by torch at import
