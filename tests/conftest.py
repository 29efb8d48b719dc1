import os

# Tests run on the CPU (tests/test_multidevice.py simulates several devices in a subprocess).
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# MuJoCo picks its offscreen GL back end at import: EGL works headless (Mesa or a GPU driver).
os.environ.setdefault("MUJOCO_GL", "egl")
