"""The worlds (the folder ``worlds/``), installed as the package ``scaleframe_worlds``.

Import them as ``scaleframe_worlds.mujoco_scout`` (the simulated Scout mini) and
``scaleframe_worlds.scout_real`` (the real robot over CAN); ``pyproject.toml`` maps the folder onto
that name (``[tool.setuptools] package-dir``). Each world registers itself through the entry-point
group ``scaleframe``.
"""
