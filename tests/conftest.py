import os

# Tests run on the CPU; keep JAX from grabbing every core for its own thread pools.
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
