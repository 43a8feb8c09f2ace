"""The meshcat visualizer: an observer plugin that draws trials live, replays runs, exports pages.

Importing this package is cheap; meshcat, MuJoCo and tornado load with :mod:`scaleframe.viz.visualizer`.
"""
