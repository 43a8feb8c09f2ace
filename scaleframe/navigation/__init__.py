"""Deployment (Algorithm 2): topological map, localization, routing, navigation and recovery."""
