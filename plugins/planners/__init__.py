"""Planners over sequences of affordance codes: MPPI (SCALE's), CEM and random shooting."""
