"""The three training stages of Algorithm 1 and the driver that runs them into a bundle.

Import :func:`scaleframe.training.driver.train` for the whole run; :mod:`scaleframe.training.config`
holds the ``[train]`` settings and stays free of torch so the core config can import it.
"""
