"""The pass planner: a scan path for any part, chosen from candidate passes by set cover and
ordered as a travelling-salesman tour (``[path] strategy = "planned"``).

1. **Candidates.** Straight lanes in ``headings`` directions over the target, a fraction
   ``1 / lanes_per_swath`` of the scanner's swath apart, projected straight down onto the part
   (as ``paths.raster``), each trimmed to the stretch within half a swath of the target and split
   where it leaves the part. Every lane gives up to four candidate passes, by how the scanner
   looks at the surface: along the surface normal (the planner tilts it only where that is out
   of reach), straight down, and tilted by ``tilt`` across the lane to either side (walls and
   slopes along the lane). Looks a surface does not allow (a sphere's passes follow its normal:
   ``Surface.on_surface``) are left out.
2. **What each candidate does**, with the run's own code: waypoint orientations
   (``planning.plan_waypoints``), frames (``frames_along``), one collision-free configuration
   within the joint limits and the J2/J3 band (``solve_frames``, which leaves out the frames no
   configuration scans), its scan time (``motion`` timing), and its frames ray cast in the cell
   (``raycast.RayCaster``: laser fan, cameras, error model, dropouts); its qualified points
   (``quality``) mark the coverage samples they sample (``coverage.Sampler``), the same
   definition a run's coverage uses.
3. **Selection.** Samples covered by the same candidates merge into one element of their summed
   area; ``setcover.solve`` picks the cheapest candidates (scan time plus an estimated link move
   each) covering ``coverage_goal`` of the target's area (HiGHS, greedy fallback, gap reported).
4. **Order.** ``tour.solve`` orders the chosen passes and picks each one's direction, on
   estimated joint-space link times (each axis's trapezoidal move at its speed and
   acceleration limits, J6 modulo a half turn as the planner may roll the scanner, plus the
   retract and approach).

The result is an ordinary path (``paths.Waypoints``) that the run plans, scans and checks like
any other; ``PassPlan`` tells what the planner estimated, for studies.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import kinematics, motion, setcover, tour
from .coverage import Sampler, Samples
from .errors import SpecError
from .paths import Waypoints
from .planning import Orientations, frames_along, plan_waypoints, solve_frames
from .quality import QualityLimits
from .raycast import RayCaster
from .robot import Robot
from .scanner import LaserLineScanner
from .surfaces import Surface, TargetCells
from .workcell import Workcell

MAX_CANDIDATES = 2000  # candidate passes a plan may evaluate
MIN_FRAMES = 3  # a candidate scanning fewer frames is dropped
POINT_STRIDE = 2  # every 2nd point of a line marks the samples (0.25 mm apart: within the gap)
LOOKS = ("normal", "down", "left", "right")
LOOK_ANGLE = np.radians(15.0)  # a look is tried where the surface strays this far from what the others see
SAMPLE_GAPS = 1.0  # the planner's coverage samples are this many coverage gaps apart (the run's: 0.5)


@dataclass(frozen=True)
class PlannerSettings:
    """How the planner searches (SI): the coverage it must reach (fraction of the target's area),
    sweep headings over a half turn, candidate lanes per swath, the tilt of the tilted looks (rad,
    0: none), the selection's time limit (s) and whether to solve the integer programme at all."""

    coverage_goal: float = 0.97
    headings: int = 4
    lanes_per_swath: int = 2
    tilt: float = np.radians(30.0)
    time_limit: float = 20.0
    use_milp: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.coverage_goal <= 1:
            raise SpecError("coverage_goal", f"must be above 0 and at most 1, got {self.coverage_goal:g}")
        if not 1 <= self.headings <= 36:
            raise SpecError("headings", f"must be 1 to 36, got {self.headings}")
        if not 1 <= self.lanes_per_swath <= 8:
            raise SpecError("lanes_per_swath", f"must be 1 to 8, got {self.lanes_per_swath}")
        if not 0 <= self.tilt <= np.radians(60):
            raise SpecError("tilt", f"must be 0 to 60 degrees, got {np.degrees(self.tilt):g}")
        if not 0 < self.time_limit <= 3600:
            raise SpecError("time_limit", f"must be above 0 and at most 3600 s, got {self.time_limit:g}")


@dataclass(frozen=True)
class Candidate:
    """One candidate pass: its waypoints (one pass), heading (rad), look (``LOOKS`` index), scan
    time (s), the joints (6,) at its first and last scanned frame, and the samples (K,) its
    qualified points sample."""

    waypoints: Waypoints
    heading: float
    look: int
    scan_time: float
    q_first: np.ndarray
    q_last: np.ndarray
    samples: np.ndarray


@dataclass(frozen=True)
class PassPlan:
    """What the planner chose and estimated: the ordered path, the candidates (all evaluated),
    the chosen ones in path order with their directions (0 as generated, 1 reversed), the
    selection (``setcover.Cover``), the estimated coverage of the goal and of all candidates
    together (fractions of the target's area), estimated scan and link times (s) and wall time
    by stage (s)."""

    waypoints: Waypoints
    candidates: list[Candidate]
    order: np.ndarray
    direction: np.ndarray
    cover: setcover.Cover
    goal: float
    coverage: float
    achievable: float
    scan_time: float
    travel_time: float
    elements: int
    seconds: dict[str, float] = field(default_factory=dict)


# -- candidates ----------------------------------------------------------------------------
def _view(look: int, e: np.ndarray, tilt: float) -> np.ndarray | None:
    """The look's fixed view direction (3,) (surface to scanner), None for the normal."""
    up = np.array([0.0, 0.0, 1.0])
    if LOOKS[look] == "normal":
        return None
    if LOOKS[look] == "down":
        return up
    side = 1.0 if LOOKS[look] == "left" else -1.0
    return np.cos(tilt) * up + np.sin(tilt) * side * e


def lanes(
    surface: Surface, target_points: np.ndarray, *, heading: float, step: float, swath: float, spacing: float
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Straight lanes along ``heading`` (rad, in the world xy plane), ``step`` m apart and centred
    on the target (one down its middle, the outermost within half a step of its edges), projected
    down onto ``surface`` and trimmed to the target (``target_points`` (S, 3) within half a
    ``swath``), waypoints ``spacing`` m apart: per run of hits, (points, normals (N, 3), travel (3,))."""
    d = np.array([np.cos(heading), np.sin(heading), 0.0])
    e = np.array([-d[1], d[0], 0.0])
    u, v = target_points @ d, target_points @ e
    top = surface.bounds()[1, 2] + 1.0
    out = []
    middle = 0.5 * (v.min() + v.max())  # the lanes are centred on the target: one runs down its middle
    count = int(np.floor(0.5 * (v.max() - v.min()) / step + 0.5))
    for lane in middle + step * np.arange(-count, count + 1):
        near = np.abs(v - lane) <= 0.5 * swath
        if not near.any():
            continue
        lo, hi = float(u[near].min()), float(u[near].max())
        s = np.linspace(lo, hi, max(2, int(np.ceil((hi - lo) / spacing)) + 1))
        origins = s[:, None] * d + lane * e + np.array([0.0, 0.0, top])
        points, normals, hit = surface.project_down(origins)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], hit.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if b - a >= 2:
                out.append((points[a:b], normals[a:b], d))
    return out


def _looks(normals: np.ndarray, cell_normals: np.ndarray, e: np.ndarray, tilt: float) -> list[int]:
    """The looks worth trying on a lane: the normal always; straight down where the lane's
    normals (N, 3) stray from the vertical by more than LOOK_ANGLE; tilted to a side where a
    target cell near the lane (normals (K, 3)) faces that side by more than LOOK_ANGLE."""
    looks = [0]
    if np.any(normals[:, 2] < np.cos(LOOK_ANGLE)):
        looks.append(1)
    if tilt > 0 and len(cell_normals):
        side = cell_normals @ e
        looks += [2] if np.any(side > np.sin(LOOK_ANGLE)) else []
        looks += [3] if np.any(side < -np.sin(LOOK_ANGLE)) else []
    return looks


def generate(
    surface: Surface, target: TargetCells, samples: Samples, scanner: LaserLineScanner,
    settings: PlannerSettings, *, waypoint_spacing: float,
) -> list[tuple[Waypoints, float, int]]:  # fmt: skip
    """Candidate passes (waypoints, heading, look) over the target (see the module docstring)."""
    swath = scanner.swath_width
    step = swath / settings.lanes_per_swath
    out = []
    for heading in np.arange(settings.headings) * np.pi / settings.headings:
        e = np.array([-np.sin(heading), np.cos(heading), 0.0])
        for points, normals, d in lanes(
            surface, samples.points, heading=heading, step=step, swath=swath, spacing=waypoint_spacing
        ):
            lane = float(np.mean(points @ e))
            u = target.centers @ d
            near = (np.abs(target.centers @ e - lane) <= 0.5 * swath) & (
                u >= (points @ d).min() - 0.5 * swath
            )
            near &= u <= (points @ d).max() + 0.5 * swath
            for look in _looks(normals, target.normals[near], e, settings.tilt):
                view = _view(look, e, settings.tilt)
                n = normals if view is None else np.broadcast_to(view, normals.shape).copy()
                if view is not None:  # a look the surface overrides (its normals) is the normal look
                    _, kept = surface.on_surface(points, n)
                    if not np.allclose(kept, n):
                        continue
                travel = d - np.sum(d * n, axis=1, keepdims=True) * n
                travel /= np.linalg.norm(travel, axis=1, keepdims=True)
                out.append(
                    (Waypoints(points, n, travel, np.zeros(len(points), dtype=int)), float(heading), look)
                )
    if len(out) > MAX_CANDIDATES:
        raise SpecError(
            "candidates",
            f"{len(out)} candidate passes exceed {MAX_CANDIDATES}: fewer headings or lanes per swath",
        )
    return out


def _qualified(frame, quality: QualityLimits, scanner: LaserLineScanner) -> np.ndarray:
    """The qualified points (K, 3) of a ``raycast.ScanFrame``, every POINT_STRIDE-th."""
    records = np.zeros(len(frame.points), dtype=[("incidence_deg", "f8"), ("standoff_error_mm", "f8")])
    records["incidence_deg"] = np.degrees(frame.incidence)
    records["standoff_error_mm"] = frame.standoff_error * 1e3
    good = quality.classify(records, scanner)[1] == 0
    return frame.points[good][::POINT_STRIDE]


def evaluate(
    passes: list[tuple[Waypoints, float, int]], *, surface: Surface, scanner: LaserLineScanner, robot: Robot,
    cell: Workcell, sampler: Sampler, quality: QualityLimits, speed: float, max_tilt: float, clearance: float,
) -> list[Candidate]:  # fmt: skip
    """Each pass planned and scanned on its own from the robot's start (see the module docstring);
    passes that scan fewer than MIN_FRAMES frames are dropped."""
    orientations = Orientations.search(max_tilt)
    caster = RayCaster(cell, scanner)
    out, frame_number = [], 0
    for waypoints, heading, look in passes:
        plan = plan_waypoints(waypoints, orientations, standoff=scanner.standoff, robot=robot)
        frames = frames_along(waypoints, plan, surface, spacing=speed / scanner.frame_rate)
        if len(frames.poses) < MIN_FRAMES:
            continue
        trajectory = solve_frames(
            frames, robot=robot, standoff=scanner.standoff, speed=speed, frame_rate=scanner.frame_rate,
            clearance=clearance, collides=cell.collides, stop=False,
        )  # fmt: skip
        scanned = np.flatnonzero(trajectory.scanning & trajectory.reachable)
        if len(scanned) < MIN_FRAMES:
            continue
        points = []
        for f in scanned:
            cell.set_joints(trajectory.q[f])
            points.append(_qualified(caster.scan(frame_number), quality, scanner))
            frame_number += 1
        cloud = np.concatenate(points)
        none = np.zeros(0, dtype=np.int64)
        reached = sampler.reached(cloud, np.zeros(len(cloud), dtype=np.int64))[0] if len(cloud) else none
        out.append(
            Candidate(
                waypoints, heading, look, float(trajectory.time[scanned[-1]] - trajectory.time[scanned[0]]),
                trajectory.q[scanned[0]], trajectory.q[scanned[-1]], np.unique(reached).astype(np.int64),
            )
        )  # fmt: skip
    return out


# -- selection -----------------------------------------------------------------------------
def elements(candidates: list[Candidate], samples: Samples):
    """The candidate-by-element cover matrix (E, C) (scipy CSR) and element areas (E,) m²: the
    samples covered by exactly the same candidates merged into one element."""
    from scipy import sparse

    rng = np.random.default_rng(0)
    keys = rng.integers(1, 2**62, size=len(candidates), dtype=np.int64).astype(np.uint64)
    signature = np.zeros(len(samples), dtype=np.uint64)
    for key, c in zip(keys, candidates, strict=True):
        signature[c.samples] += key  # wraps: a sum of 64-bit random keys names the set
    covered = np.flatnonzero(signature != 0)
    unique, element = np.unique(signature[covered], return_inverse=True)
    areas = np.bincount(element, samples.areas[covered], minlength=len(unique))
    element_of = np.full(len(samples), -1, dtype=np.int64)
    element_of[covered] = element
    rows, cols = [], []
    for j, c in enumerate(candidates):
        e = np.unique(element_of[c.samples])
        rows.append(e)
        cols.append(np.full(len(e), j))
    r = np.concatenate(rows) if rows else np.zeros(0, int)
    k = np.concatenate(cols) if cols else np.zeros(0, int)
    matrix = sparse.csr_matrix((np.ones(len(r)), (r, k)), shape=(len(unique), len(candidates)))
    return matrix, areas


# -- order ---------------------------------------------------------------------------------
def _j6_nearest(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """``qb`` (..., 6) with J6 turned by a half turn where that brings it nearer ``qa`` (the
    planner rolls the scanner a half turn about its axis where that keeps it nearer)."""
    qa = np.asarray(qa, dtype=float)
    out = np.array(np.broadcast_to(qb, np.broadcast_shapes(np.shape(qa), np.shape(qb))), dtype=float)
    out[..., 5] -= np.pi * np.round((out[..., 5] - qa[..., 5]) / np.pi)
    return out


def link_estimate(qa: np.ndarray, qb: np.ndarray, robot: Robot) -> np.ndarray:
    """A quick estimate (...,) s of the move between joints ``qa`` and ``qb`` (..., 6): the slowest
    axis's trapezoidal move at its speed and acceleration limits plus one jerk ramp, J6 modulo
    a half turn. Used to find near neighbours; ``Links`` times the moves themselves."""
    limits = robot.limits
    delta = np.abs(limits.controller(_j6_nearest(qa, qb)) - limits.controller(qa))
    v, a = limits.speed, limits.acceleration
    t = np.where(delta >= v**2 / a, delta / v + v / a, 2.0 * np.sqrt(delta / a))
    return np.max(t + (a / limits.jerk) * (delta > 0), axis=-1)


@dataclass(frozen=True)
class Links:
    """Link moves between passes as the run makes them: from a pass's last frame retract by the
    clearance along the scanner axis, travel, approach the next pass's first frame, each a
    jerk-limited point-to-point move (``motion.point_to_point``), timed here without the
    collision checks (the run retries a colliding one further out)."""

    robot: Robot
    standoff: float
    clearance: float
    dt: float

    def retreat(self, q: np.ndarray) -> np.ndarray:
        """The joints (6,) in ``q``'s configuration with the beam the clearance back along the
        scanner axis (``q`` itself where that is out of reach)."""
        if self.clearance <= 0:
            return q
        robot = self.robot
        beam = robot.fk(q, "beam", standoff=self.standoff)
        solutions = robot.ik(beam @ kinematics.translation_z(-self.clearance), "beam", standoff=self.standoff)
        branch = int(robot.configuration_index(q))
        found, valid = kinematics.solutions_within_limits(solutions[branch : branch + 1], robot.limits)
        best = kinematics.nearest_candidate(found, valid, q, robot.limits)
        return q if best < 0 else found[best]

    def seconds(self, qa: np.ndarray, qb: np.ndarray) -> float:
        """The point-to-point move (s) from rest at ``qa`` to rest at ``qb`` (J6 modulo a half turn)."""
        limits = self.robot.limits
        qb = _j6_nearest(qa, qb)
        if np.allclose(qa, qb):
            return 0.0
        return motion.point_to_point(limits.controller(qa), limits.controller(qb), limits, self.dt).duration

    def costs(self, chosen: list[Candidate]) -> tuple[np.ndarray, np.ndarray]:
        """Link times (K, 2, K, 2) between the passes' ends and starts in both directions, and
        from the robot's start (K, 2), for ``tour.solve``."""
        k = len(chosen)
        first = [c.q_first for c in chosen]
        last = [c.q_last for c in chosen]
        ends = [(last[p], first[p]) for p in range(k)]  # forwards ends at the last frame
        out_of: dict[tuple[int, int], tuple[np.ndarray, float]] = {}  # (pass, direction) -> retract
        for p in range(k):
            for d in (0, 1):
                r = self.retreat(ends[p][d])
                out_of[p, d] = (r, self.seconds(ends[p][d], r))
        cost = np.zeros((k, 2, k, 2))
        from_start = np.zeros((k, 2))
        for q in range(k):
            for e in (0, 1):
                r_in, t_in = out_of[q, 1 - e]  # the approach to a start mirrors the retract from it
                from_start[q, e] = self.seconds(self.robot.start, r_in) + t_in
                for p in range(k):
                    for d in (0, 1):
                        r_out, t_out = out_of[p, d]
                        cost[p, d, q, e] = t_out + self.seconds(r_out, r_in) + t_in
        return cost, from_start

    def typical(self, candidates: list[Candidate], *, sample: int = 24) -> float:
        """A typical link time (s) into a pass: the median over up to ``sample`` passes of the
        move from the pass nearest to it (by ``link_estimate``)."""
        if len(candidates) < 2:
            return 0.0
        first = np.array([c.q_first for c in candidates])
        last = np.array([c.q_last for c in candidates])
        times = []
        for j in np.linspace(0, len(candidates) - 1, min(sample, len(candidates))).astype(int):
            ends = np.concatenate([last, first])
            t = link_estimate(ends, first[j], self.robot)
            t[[j, j + len(candidates)]] = np.inf
            i = int(np.argmin(t))
            qa = ends[i]
            ra, rb = self.retreat(qa), self.retreat(first[j])
            times.append(self.seconds(qa, ra) + self.seconds(ra, rb) + self.seconds(rb, first[j]))
        return float(np.median(times))


def reverse(waypoints: Waypoints) -> Waypoints:
    """The same pass scanned backwards."""
    return Waypoints(
        waypoints.points[::-1].copy(),
        waypoints.normals[::-1].copy(),
        -waypoints.travel[::-1],
        waypoints.pass_index,
    )


def join(passes: list[Waypoints]) -> Waypoints:
    """Passes one after another, numbered 0, 1, ..."""
    if not passes:
        empty = np.zeros((0, 3))
        return Waypoints(empty, empty, empty, np.zeros(0, dtype=int))
    return Waypoints(
        np.concatenate([p.points for p in passes]),
        np.concatenate([p.normals for p in passes]),
        np.concatenate([p.travel for p in passes]),
        np.concatenate([np.full(len(p), k) for k, p in enumerate(passes)]),
    )


def plan(
    surface: Surface, target: TargetCells, scanner: LaserLineScanner, robot: Robot, cell: Workcell,
    quality: QualityLimits, settings: PlannerSettings, *, max_gap: float, speed: float, max_tilt: float,
    clearance: float, waypoint_spacing: float,
) -> PassPlan:  # fmt: skip
    """Plan a path over ``target`` (see the module docstring); ``max_gap`` (m) is the coverage
    rule's, the rest as the run's (m/s, rad, m)."""
    seconds = {}
    t0 = time.perf_counter()
    samples = Samples.of(target, SAMPLE_GAPS * max_gap)
    passes = generate(surface, target, samples, scanner, settings, waypoint_spacing=waypoint_spacing)
    t1 = time.perf_counter()
    seconds["candidates"] = t1 - t0
    sampler = Sampler(samples, max_gap)
    candidates = evaluate(
        passes, surface=surface, scanner=scanner, robot=robot, cell=cell, sampler=sampler, quality=quality,
        speed=speed, max_tilt=max_tilt, clearance=clearance,
    )  # fmt: skip
    t2 = time.perf_counter()
    seconds["evaluate"] = t2 - t1
    if not candidates:
        raise SpecError("candidates", "no candidate pass reaches the target within the robot's limits")
    links = Links(robot, scanner.standoff, clearance, 1.0 / scanner.frame_rate)
    matrix, areas = elements(candidates, samples)
    total = samples.area
    # Each pass costs its scan time and a typical link move into it.
    costs = np.array([c.scan_time for c in candidates]) + links.typical(candidates)
    cover = setcover.solve(
        matrix, areas, costs, settings.coverage_goal * total, time_limit=settings.time_limit,
        use_milp=settings.use_milp,
    )  # fmt: skip
    t3 = time.perf_counter()
    seconds["select"] = t3 - t2
    chosen = [candidates[j] for j in cover.chosen]
    cost, from_start = links.costs(chosen)
    found = tour.solve(cost, from_start)
    ordered = [chosen[p] for p in found.order]
    path = join(
        [reverse(c.waypoints) if d else c.waypoints for c, d in zip(ordered, found.direction, strict=True)]
    )
    travel = found.cost
    if ordered:  # and the retract at the end of the program
        q_end = ordered[-1].q_first if found.direction[-1] else ordered[-1].q_last
        travel += links.seconds(q_end, links.retreat(q_end))
    seconds["order"] = time.perf_counter() - t3
    return PassPlan(
        waypoints=path,
        candidates=candidates,
        order=cover.chosen[found.order],
        direction=found.direction,
        cover=cover,
        goal=settings.coverage_goal,
        coverage=cover.area / total if total > 0 else 0.0,
        achievable=float(areas.sum()) / total if total > 0 else 0.0,
        scan_time=float(sum(c.scan_time for c in chosen)),
        travel_time=travel,
        elements=len(areas),
        seconds=seconds,
    )
