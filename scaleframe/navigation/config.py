"""Settings of the map, localization, navigation and recovery: the ``[map]``, ``[navigation]``
and ``[recovery]`` sections of the config. Defaults from the paper and its official code."""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar

from pydantic import AfterValidator, BeforeValidator, ConfigDict, Field

from scaleframe.retired import RetiringSettings


def off_is_none(value: Any) -> Any:
    """A setting's ``"off"`` (what TOML and ``--set`` can say for "not set") as None."""
    return None if isinstance(value, str) and value.strip().lower() in ("off", "none") else value


def _open_unit(value: float | None) -> float | None:
    if value is not None and not 0.0 < value < 1.0:
        raise ValueError('a quantile should lie between 0 and 1 (both excluded), or be "off"')
    return value


#: a quantile that may be off: a float in (0, 1), or None ("off" in TOML and ``--set``, which have no null)
OptionalQuantile = Annotated[float | None, BeforeValidator(off_is_none), AfterValidator(_open_unit)]


class _Section(RetiringSettings):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class MapConfig(_Section):
    """Building the topological map from a dataset (``scaleframe map``).

    Edges mean "the robot can drive this": the steps each trajectory drove (forward in time only),
    and edges between trajectories only where a match is verified as loop closures are in SLAM
    (see :mod:`scaleframe.navigation.topological_map`). Costs are metres of driving.
    """

    node_min_distance_m: float = Field(1.0, gt=0)  # keep a frame when the robot moved this far ...
    node_min_turn_rad: float = Field(0.5, gt=0)  # ... or turned this much (odometry)
    # a cross edge's place match: V(z_i, z_j) and V(z_j, z_i) both >= v_edge (about 14 steps)
    v_edge: float = -14.0
    # ... and its sequences: the s nodes before or after i and j (one side is enough: trajectories
    # merge and part at a place) match pairwise in order, every V(z_{i+k}, z_{j+k}) >= v_sequence,
    # and their odometry agrees with the matched relative motion
    sequence: int = Field(5, ge=1)
    v_sequence: float = -13.0
    odometry_tolerance_m: float = Field(0.7, gt=0)  # relative motion of the two sequences, per node
    odometry_tolerance_rad: float = Field(0.4, gt=0)
    # ... and consistent with the rest of the data (scaleframe.navigation.loop_closure): matches
    # grouped into one hypothesis per matched stretch (ends within stretch_gap nodes, chained),
    # tested pairwise and around cycles of three recordings through the odometry, whose error
    # after L m driven is odometry_sigma_m + odometry_sigma_per_m * L (and the same for the
    # heading), at a chi-square bound of consistency_chi2 (3 degrees of freedom; 11.34: 99 %)
    stretch_gap: int = Field(3, ge=1)
    odometry_sigma_m: float = Field(0.3, gt=0)
    odometry_sigma_per_m: float = Field(0.04, ge=0)
    odometry_sigma_rad: float = Field(0.05, gt=0)
    odometry_sigma_rad_per_m: float = Field(0.003, ge=0)
    consistency_chi2: float = Field(11.34, gt=0)
    # costs, in metres of driving: a step costs its odometry length plus this per radian turned
    # (a turn on the spot at ~1 rad/s takes as long as ~0.5 m of driving) ...
    turn_cost_m_per_rad: float = Field(0.5, ge=0)
    # ... and a cross edge this much, plus its doubt: doubt_m_per_step for every step of -V at the
    # place match (V = -5: 1.25 m more), so no route takes a doubtful jump to save a little driving
    cross_cost_m: float = Field(1.0, ge=0)
    doubt_m_per_step: float = Field(0.25, ge=0)
    # the node pairs proposed as cross edges are each node's 48 most similar by the place
    # recognizer's descriptor (the bundle's, on the node images; topological_map.CANDIDATES); V
    # verifies them (v_edge, v_sequence above)

    # the pose graph (scaleframe.navigation.pose_graph): every node placed in one metric frame from
    # the recordings' odometry and the chosen loop closures by a robust solve (GNC in gtsam); a
    # closure whose two nodes the solve still puts farther apart than metric_reject_m is dropped,
    # and node pairs it puts within metric_gate_m of each other, facing within metric_heading_rad,
    # are matched from one frame: place similarity >= metric_place. These are the matches no
    # sequence can verify: a robot turning on the spot, a junction where two recordings meet and
    # part; metric_gate_m = 0 adds none
    metric_gate_m: float = Field(2.5, ge=0)
    metric_heading_rad: float = Field(0.6, gt=0, le=math.pi)
    metric_place: float = Field(0.6, ge=-1, le=1)
    metric_reject_m: float = Field(5.0, gt=0)
    batch: int = Field(8192, ge=1)  # value evaluations per batch

    #: settings an experiment retired: (their old default, what replaced them)
    retired_section: ClassVar[str] = "map"
    retired_fields: ClassVar[dict[str, tuple[Any, str]]] = {
        "detour_max_m": (40.0, "loop closures are chosen for global consistency (map.consistency_chi2)"),
        "detour_cross_m": (5.0, "loop closures are chosen for global consistency (map.consistency_chi2)"),
        "detour_weight": (0.0, "a cross edge costs map.cross_cost_m and its doubt"),
        "metric_cost": (0.0, "a cross edge costs map.cross_cost_m and its doubt"),
        "prune_below": (None, "a map keeps every driven step"),
        "match_by": ("value", "V verifies every match (map.v_edge, map.v_sequence)"),
        "place_edge": (0.85, "V verifies every match (map.v_edge)"),
        "place_sequence": (0.75, "V verifies every match's sequences (map.v_sequence)"),
        "sequence_sides": ("either", "one side's sequence verifies a match (map.sequence)"),
        "propose_by": ("place", "the place recognizer proposes the cross edges"),
        "candidates": (48, "each node proposes its 48 most similar nodes by place descriptor"),
    }



class NavigationConfig(_Section):
    """Localization and driving along the route."""

    v_loc: float = -10.0  # lost when max_node V(z_t, z_node) < v_loc (the paper's V_loc)
    window: int = Field(6, ge=0)  # nodes either side of the last node, and its graph neighbours
    prefilter: int = Field(256, ge=1)  # global search: V re-ranks this many latent nearest nodes
    # maps larger than this prefilter in a PCA projection of the latents (approximate, 4x less memory
    # traffic); smaller ones use exact latent distances
    exact_prefilter_below: int = Field(20_000, ge=1)
    prefilter_dims: int = Field(32, ge=1)
    # where the goal image is on the map: "value", the node V scores highest among the latent
    # nearest (the paper), or "place", of the goal image's best place matches (the bundle's place
    # recognizer, on the map's node images) within 0.05 of the best similarity, the one the most
    # map nodes have a route to (a look-alike node at the end of one trajectory may have none)
    goal_lookup: str = Field("value", pattern="^(value|place)$")
    # every frame is localized by a belief carried from frame to frame (BeliefTracker); its
    # likelihood: "value", a belief over the nodes weighed by exp(V(z_t, z_n) / 5) (the paper
    # localizes by V; its stay, temperature and support are fixed: localization.BELIEF_STAY);
    # "lost" is V's word at the belief's mode
    belief_likelihood: str = Field("value", pattern="^(value|place)$")
    # "place": the belief is poses in the map's pose-graph frame (the map's metric_pose) moved by
    # the frames' wheel odometry and weighed by the place similarity (the bundle's place recognizer
    # on the frame and on the map's node images) of the nodes near each
    # (scaleframe.navigation.particles): where a drive leaves the other trajectories' coverage the
    # poses hold its place. The robot is then lost when its best place match is below the
    # lost_place_quantile of what the map's own nodes reach against the nodes of other trajectories
    # (scaleframe.navigation.place_index), and V keeps its role along the route and in recovery.
    # The poses' count, their similarity floor and the share drawn anew each frame are fixed
    # (scaleframe.navigation.localization.PARTICLES)
    # ... and the robot is still on its route where a node of the route's stretch ahead is within
    # this much of the frame's best place match (its node may be another trajectory's of the place)
    route_place_margin: float = Field(0.1, ge=0)
    # on a map with the pose graph's node poses (MapConfig.metric_gate_m), where the robot is on its
    # route is the route node of the stretch ahead whose pose is nearest the localized node's, within
    # 2 m and route_near_rad; a map whose places have a dozen nodes on as many trajectories (the
    # pose graph joins them all) otherwise puts the robot on a node behind it as often as ahead,
    # and the waypoint with it
    route_near_rad: float = Field(0.8, gt=0)
    # the frame's most similar nodes a robot localized on a node with no route may hand over to
    place_candidates: int = Field(256, ge=1)
    particle_temperature: float = Field(0.2, gt=0)  # a pose's likelihood exp((s - s_max) / temperature)
    # s: the best similarity among the nodes within particle_near_m and particle_near_rad of a pose
    particle_near_m: float = Field(1.5, gt=0)
    particle_near_rad: float = Field(0.6, gt=0, le=math.pi)
    # the localized node: each pose votes for the node within 3 m (and particle_near_rad) nearest
    # it, a turn counted at 0.5 m per rad and each unit of similarity the node falls short of the
    # frame's best match at 5 m (localization.PARTICLE_NODE_M, PARTICLE_SIMILARITY_M)
    particle_candidates: int = Field(64, ge=1)  # the best matches poses are drawn about
    # the odometry's noise per frame: this much, plus this much per metre (and per radian) moved
    particle_noise_m: float = Field(0.03, ge=0)
    particle_noise_per_m: float = Field(0.05, ge=0)
    particle_noise_rad: float = Field(0.01, ge=0)
    particle_noise_per_rad: float = Field(0.05, ge=0)
    particle_seed: int = 0
    lost_place_quantile: float = Field(0.02, gt=0, lt=1)
    # a robot off the paths may still see the landmarks the paths see (the place recognizer reads
    # the top of the frame); the ground just ahead of it tells: when set, the robot is also lost
    # while the controller's ground novelty of the frame (Controller.ground_novelty, the pose
    # controller's: the most familiar patch of the nearest ground against the ground the data
    # drove on) is above this quantile of the map's node images' own (a method may set it:
    # SCALE's 0.99; "off" turns it off, as TOML has no null)
    lost_ground_quantile: OptionalQuantile = None
    # recovery (Algorithm 2) begins once the robot has been lost this many frames in a row; before
    # that it drives on from its best node, as a robot without recovery does (a lost spell of one
    # or two frames is the localization's flicker, not the robot off the map)
    recover_after_frames: int = Field(3, ge=1)
    v_reached: float = -3.0  # a waypoint counts as reached when V(z_t, z_wp) >= v_reached
    lookahead: int = Field(3, ge=1)  # waypoint at most this many nodes ahead on the route
    # the route is planned once and kept while the robot is localized on or near it (a node of the
    # route ahead, or one of their window); it is planned again after a recovery, after this many
    # frames in a row localized off it, or when a waypoint is not reached within waypoint_budget_s
    # (that edge is then left out of routes for the rest of the trial). Planned again off the route
    # within 3 m (odometry) of where it was last on it, the robot keeps the route it has when that
    # costs no more by the map than the new one (scaleframe.navigation.navigator.KEEP_ROUTE_M)
    off_route_frames: int = Field(3, ge=1)
    waypoint_budget_s: float = Field(20.0, gt=0)
    # after the goal node, a final approach drives on the goal image until V says the goal is here
    v_arrive: float = -2.0  # arrived when V(z_t, z_g) >= v_arrive at the goal node or on the final approach
    max_steps: int = Field(1500, ge=1)  # time limit in control steps (5 minutes at 5 Hz)
    no_progress_s: float = Field(30.0, gt=0)  # intervention: no progress toward the goal for this long
    # success is judged within the world's own goal radius (world.goal_radius, 1 m), the one radius
    # the judge reads (no setting here)

    #: settings an experiment retired: (their old default, what replaced them)
    retired_section: ClassVar[str] = "navigation"
    retired_fields: ClassVar[dict[str, tuple[Any, str]]] = {
        "localization": ("bayes", "a belief over the nodes localizes every frame (navigation.belief_*)"),
        "place_motion": ("odometry", "the place likelihood's belief is poses carried by odometry"),
        "place_temperature": (0.02, "the place likelihood's belief is poses carried by odometry "
                                    "(navigation.particle_temperature)"),
        "goal_candidates": (8, "the goal's place matches within 0.05 of the best are weighed, at most 8"),
        "goal_margin": (0.05, "the goal's place matches within 0.05 of the best are weighed"),
        "belief_eps": (1e-4, "the belief's chance of being anywhere is fixed at 1e-4"),
        "belief_latent_scale": (1.0, "the belief weighs V (navigation.belief_likelihood = value) or the place "
                                     "similarity (= place)"),
        "route_near_m": (2.0, "the robot is on its route within 2 m by the map's node poses"),
        "held_prior_m": (0.0, "localization alone places the robot on the map"),
        "held_prior_frames": (10, "localization alone places the robot on the map"),
        "particles": (500, "the place belief holds 500 poses"),
        "particle_gap_similarity": (0.75, "a pose near no node counts a similarity of 0.75"),
        "particle_inject": (0.002, "0.2 % of the poses are drawn anew each frame"),
        "lost_place_frames": (1, "lost by the frame's own best place match (navigation.lost_place_quantile)"),
        "lost_novelty_quantile": (None, "lost by the ground ahead (navigation.lost_ground_quantile)"),
        "lost_novelty_frames": (5, "lost by the ground ahead (navigation.lost_ground_quantile)"),
        "lost_ground_frames": (1, "the ground gate reads each frame by itself (navigation.lost_ground_quantile)"),
        "off_route_m": (0.0, "off the route after navigation.off_route_frames frames"),
        "keep_route_m": (3.0, "within 3 m of the route the robot keeps it unless the new one is cheaper"),
        "belief_stay": (0.8, "V's node belief stays at a node with chance 0.8 each frame"),
        "belief_temperature": (5.0, "V's node belief weighs exp(V / 5)"),
        "belief_support": (256, "V scores the 256 nodes of the belief's largest mass every frame"),
        "particle_node_m": (3.0, "a pose votes for the node within 3 m nearest it"),
        "particle_similarity_m": (5.0, "a pose's vote counts each unit of similarity a node falls short "
                                       "of the best match at 5 m"),
    }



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
