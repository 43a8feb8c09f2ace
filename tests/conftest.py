import os

# Rendering is headless everywhere scaleframe's tests run.
os.environ.setdefault("MUJOCO_GL", "egl")

# What runs keep between them (scaleframe.navigation.precomputed) goes to a folder of the test
# run's own, never to the user's cache; subprocesses inherit it.
if "SCALEFRAME_CACHE_DIR" not in os.environ:
    import tempfile

    os.environ["SCALEFRAME_CACHE_DIR"] = tempfile.mkdtemp(prefix="scaleframe-test-cache-")
