"""Evaluation (the paper's Table I and II in simulation): fixed trials, interventions, metrics."""
