"""scaleframe's own components (the folder ``plugins/``), installed as the package ``scaleframe_plugins``.

Import them as ``scaleframe_plugins.<kind>...``; ``pyproject.toml`` maps the folder onto that name
(``[tool.setuptools] package-dir``). Each sub-package registers its components through the entry-point
group ``scaleframe``, exactly as a third-party package does. The core (``scaleframe/``) never imports
this package at module level: it finds the components through the plugin manager.
"""
