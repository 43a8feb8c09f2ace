"""The three training stages of Algorithm 1 and the driver that runs them into a bundle.

Import :func:`scaleframe.training.driver.train` for the whole run. The contract a trainable
component implements is in :mod:`scaleframe.interfaces` (``TrainsItself`` and the default stages'
protocols); a stage receives a :class:`~scaleframe.training.run.TrainingRun` and runs its updates
through :func:`scaleframe.training.loop.stage_loop`. :mod:`scaleframe.training.config` holds the
``[train]`` settings and reads the presets (``presets/NAME.toml``); it stays free of torch so the
core config can import it. Nothing here imports a plugin: the VQ-VAE's stage 1, the conv
encoder's and ViNG's stage 2 live with their components.
"""
