import os

# Tests run on the CPU; keep JAX from grabbing every core for its own thread pools.
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# MuJoCo picks its offscreen GL back end at import: EGL works headless (Mesa or a GPU driver).
os.environ.setdefault("MUJOCO_GL", "egl")
