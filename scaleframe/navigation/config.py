"""Settings of the map, localization, navigation and recovery: the ``[map]``, ``[navigation]``
and ``[recovery]`` sections of the config. Defaults from the paper and its official code."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class MapConfig(_Section):
    """Building the topological map from a dataset (``scaleframe map``)."""

    node_min_distance_m: float = Field(1.0, gt=0)  # keep a frame when the robot moved this far ...
    node_min_turn_rad: float = Field(0.5, gt=0)  # ... or turned this much (odometry)
    # edge i -> j when V(z_i, z_j) >= v_edge (about 14 steps apart) and its sequences match as well
    v_edge: float = -14.0
    # drop an edge when V doubts it both ways: V_ij and V_ji below this. Near V_min (-30), as only a
    # trajectory step can be that doubtful: at -15 it cut 109 of the garden's steps, nearly all
    # turns on the spot (0.4 m, 0.6 rad apart), and broke the trajectories' chains
    prune_below: float = -25.0
    # an edge that is not a trajectory step needs the sequences around its ends to match too: the
    # median V over the s nodes before and after both ends >= v_edge (0 turns the check off).
    # Measured on the garden (world seed 0): V alone at -8 joined places > 5 m apart with 47 % of its
    # edges; s = 4 at -14: 2.8 % of the edges, 84 % of node pairs routable (see results/README.md).
    sequence: int = Field(4, ge=0)
    candidates: int = Field(48, ge=1)  # latent nearest neighbours per node scored by V for edges
    batch: int = Field(8192, ge=1)  # value evaluations per batch


class NavigationConfig(_Section):
    """Localization and driving along the route."""

    v_loc: float = -10.0  # lost when max_node V(z_t, z_node) < v_loc (the paper's V_loc)
    window: int = Field(6, ge=0)  # nodes either side of the last node, and its graph neighbours
    prefilter: int = Field(256, ge=1)  # global search: V re-ranks this many latent nearest nodes
    # maps larger than this prefilter in a PCA projection of the latents (approximate, 4x less memory
    # traffic); smaller ones use exact latent distances
    exact_prefilter_below: int = Field(20_000, ge=1)
    prefilter_dims: int = Field(32, ge=1)
    # "bayes": a belief over the nodes carried from frame to frame (BeliefTracker); "window": the
    # best node by V in a window around the last one, a global search when the window fails
    localization: str = Field("bayes", pattern="^(bayes|window)$")
    belief_stay: float = Field(0.8, gt=0, le=1)  # chance of staying at a node from one frame to the next
    # chance of being anywhere (kidnapping, a wrong belief), and the likelihood's exp(V / temperature),
    # V in steps. On 6 held-out garden trajectories driven through the map without their own nodes,
    # the share of frames localized within 3 m: window 0.57, bayes 0.63 (T 2, eps 1e-2) to 0.67 (T 5,
    # eps 1e-4); T 10, stay 0.6 or 0.9 and a support of 1024 gave 0.66-0.67
    belief_eps: float = Field(1e-4, ge=0, lt=1)
    belief_temperature: float = Field(5.0, gt=0)
    belief_support: int = Field(256, ge=1)  # nodes of the belief's mass that V scores every frame
    # the belief's likelihood: "value", exp(V(z_t, z_n) / temperature) (the paper localizes by V), or
    # "latent", exp(-||z_t - z_n|| / (latent_scale * s)) with s the median latent distance between
    # consecutive nodes of a trajectory; "lost" is V's word at the belief's mode either way
    belief_likelihood: str = Field("value", pattern="^(value|latent)$")
    belief_latent_scale: float = Field(1.0, gt=0)
    # the paper's "lost" is V alone, and V is overconfident away from the data: 6 m and more from
    # any garden node, facing anywhere, the best node's V is -4.3 (median), inside V_loc. When set,
    # the robot is also lost while the novelty of its frames (the mean over the last
    # ``lost_novelty_frames``) is above this quantile of the map nodes' own novelty; it then counts
    # as localized again only once both V and the novelty say so
    lost_novelty_quantile: float | None = Field(None, gt=0, lt=1)
    lost_novelty_frames: int = Field(5, ge=1)
    v_reached: float = -3.0  # a waypoint counts as reached when V(z_t, z_wp) >= v_reached
    lookahead: int = Field(3, ge=1)  # waypoint at most this many nodes ahead on the route
    v_arrive: float = -2.0  # arrived when at the goal node and V(z_t, z_g) >= v_arrive
    max_steps: int = Field(1500, ge=1)  # time limit in control steps (5 minutes at 5 Hz)
    no_progress_s: float = Field(30.0, gt=0)  # intervention: no progress toward the goal for this long
    # success is judged within the world's own goal radius (world.goal_radius, 1 m), the one radius


class RecoveryConfig(_Section):
    """The recovery cost (the paper's cost function) and its planner's horizon.

    c = nov * T(z_K) + goal * ||z_K - z_g||^2 + sum_k [reach * max(0, V_loc - V_k)
        - prior * log p(u_k)] + aggressive * max(0, dtheta_min - |dtheta_K|)
    """

    # the one switch of recovery: --no-recovery and a method without it (method.recovery = false) set it
    enabled: bool = True
    horizon: int = Field(4, ge=1)  # K imagined subgoals
    # 0: no novelty term, as a method without it (method.novelty_cost = false, the w/o RND ablations) sets
    weight_novelty: float = Field(1.0, ge=0)
    weight_goal: float = Field(0.0, ge=0)  # official code: 1, but latents far from the goal are the norm when lost
    weight_reach: float = Field(1.0, ge=0)
    weight_prior: float = Field(0.2, ge=0)  # -0.2 log p(u) = 0.1 ||u||^2 + const, as the official code
    weight_aggressive: float = Field(0.0, ge=0)  # official code: 100 with dtheta_min 0.25
    dtheta_min: float = Field(0.25, ge=0)
    subgoal_seconds: float = Field(1.0, gt=0)  # time to reach one imagined subgoal, for dtheta
    seed: int = 0
