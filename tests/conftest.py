import os

# Rendering is headless everywhere scaleframe's tests run.
os.environ.setdefault("MUJOCO_GL", "egl")
