"""A scenario: a validated scenario document (``config``) and what it builds, a :class:`ScanJob`.

This is the only module that reads scenario keys: it converts the file units (mm, degrees) to SI
once, builds the domain objects, and turns their :class:`SpecError` into a :class:`ScenarioError`
naming the scenario key.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np

from . import config, limits, passplan, paths, program, transforms
from .checks import Checks
from .coverage import CoverageRule, Samples
from .errormodel import ErrorModel, PoseError
from .errors import ScenarioError, SpecError
from .job import ScanJob
from .quality import QualityLimits
from .robot import Robot, RobotOverrides, load_robot
from .scanner import LaserLineScanner, ScannerSpecification
from .surfaces import MeshSurface, Sphere, Surface, TargetCells
from .workcell import Workcell

MIN_PART_SIZE, MAX_PART_SIZE = 0.005, 10.0  # m: a mesh outside this span is almost surely a unit error

MM, DEG = 1e-3, np.pi / 180.0
T = TypeVar("T")

# The scenario key of each field a domain object (or the path strategies) may name in a SpecError.
SPEC_KEYS: dict[object, dict[str, str]] = {
    passplan: {
        "coverage_goal": "path.coverage_goal",
        "headings": "path.headings",
        "lanes_per_swath": "path.lanes_per_swath",
        "tilt": "path.tilt_deg",
        "time_limit": "path.time_limit_s",
        "candidates": "path.strategy",
    },
    paths: {
        "spacing": "path.overlap",
        "waypoint_spacing": "path.waypoint_spacing_mm",
        "frames": "path.speed_mm_s",
    },
    LaserLineScanner: {
        "standoff": "scanner.standoff_mm",
        "depth_of_field": "scanner.depth_of_field_mm",
        "cross_spacing": "scanner.cross_spacing_mm",
        "camera_positions": "scanner.camera_positions_mm",
        # the error model's fields (built with the scanner)
        "noise": "scanner.noise_mm",
        "noise_floor": "scanner.noise_floor_mm",
        "depth_gain": "scanner.noise_depth_gain",
        "dropout_incidence": "scanner.dropout_incidence_deg",
        "dropout_depth": "scanner.dropout_depth",
        "edge_dropout": "scanner.edge_dropout",
        "drift": "scanner.tracker_error_mm",
        "jitter": "scanner.tracker_jitter_mm",
        "correlation": "scanner.pose_correlation_mm",
    },
    Sphere: {
        "radius": "component.radius_mm",
        "cell_size": "target.cell_mm",
        "sample_spacing": "target.max_gap_mm",
    },
    MeshSurface: {
        "path": "component.path",
        "crease_angle": "component.crease_angle_deg",
        "target": "target",
        "cell_size": "target.cell_mm",
        "sample_spacing": "target.max_gap_mm",
    },
    Robot: {
        "preset": "robot.preset",
        "file": "robot.file",
        "limits": "robot.limits",
        "range": "robot.range_deg",
        "start": "robot.range_deg",
        "speed": "robot.speed_deg_s",
        "acceleration": "robot.acceleration_deg_s2",
        "jerk": "robot.jerk_deg_s3",
        "interference": "robot.interference_deg",
    },
    QualityLimits: {
        "max_sigma": "target.max_sigma_mm",
        "max_incidence": "target.max_incidence_deg",
        "max_depth_offset": "target.max_depth_offset",
    },
    CoverageRule: {"max_gap": "target.max_gap_mm", "min_hole_area": "target.min_hole_mm2"},
}


@contextmanager
def _keys(kind: object, extra: Mapping[str, str] | None = None) -> Iterator[None]:
    """Re-raise a SpecError of ``kind`` as a ScenarioError naming the scenario key (``extra``:
    field -> key mappings that take precedence)."""
    try:
        yield
    except SpecError as exc:
        key = {**SPEC_KEYS[kind], **(extra or {})}.get(exc.field, exc.field)
        raise ScenarioError(f"{key}: {exc.message}") from exc


def _built(kind: object, make: Callable[[], T]) -> T:
    with _keys(kind):
        return make()


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: ``data`` holds the resolved document (every default filled, file
    units); ``base_dir`` resolves its relative paths; ``name`` names its outputs."""

    data: dict
    base_dir: Path
    name: str
    source: Path | None = None  # the scenario file (None: the embedded default)

    @classmethod
    def load(cls, path: str | Path | None = None, *, seed: int | None = None) -> Scenario:
        """Load and validate ``path`` (None: the embedded default). ``seed`` overrides scanner.seed.
        Everything but the part's file is checked here; ``build`` reads the part."""
        if path is None:
            text, base, name = config.default_text(), Path.cwd(), "default"
        else:
            path = Path(path)
            if not path.is_file():
                raise ScenarioError(f"scenario file not found: {path}")
            try:
                text = path.read_text()
            except (OSError, UnicodeDecodeError) as exc:
                raise ScenarioError(f"{path}: cannot read the scenario file: {exc}") from exc
            base, name = path.parent, path.stem
        scenario = cls(config.parse(text, source=str(path or "default scenario")), base, name, path)
        scenario = scenario if seed is None else scenario.with_seed(seed, key="--seed")
        scenario.scanner()  # the domain objects' own rules
        scenario.robot()
        scenario.quality()
        scenario.coverage()
        return scenario

    @classmethod
    def from_run(cls, document: dict, *, base_dir: Path) -> Scenario:
        """The scenario a run was made with: the ``scenario`` of its metrics.json (its relative
        paths resolved from ``base_dir``), validated again."""
        data = {k: v for k, v in document.items() if k != "name"}
        return cls(config.validate(data), Path(base_dir), str(document.get("name", "run")))

    def with_seed(self, seed: int, *, key: str = "scanner.seed") -> Scenario:
        """This scenario with scanner.seed = ``seed``, validated (``key`` names it in an error)."""
        data = copy.deepcopy(self.data)
        data["scanner"]["seed"] = config.check_value("scanner.seed", seed, name=key)
        return Scenario(data, self.base_dir, self.name, self.source)

    def with_values(self, values: Mapping[str, Any]) -> Scenario:
        """This scenario with the dotted keys of ``values`` set (file units, e.g.
        ``{"scanner.points_per_line": 600, "component.pose.position_mm": [2000.0, 0.0, 0.0]}``),
        validated as a whole. A depth of field given as a width stays the band it resolved to;
        a new ``scanner.model`` changes the scanner keys still at the old preset's values."""
        data = copy.deepcopy(self.data)
        if "scanner.model" in values:  # the keys left at the old preset's values follow the new one
            data["scanner"] = config.with_model(
                data["scanner"], config.check_value("scanner.model", values["scanner.model"])
            )
        for key, value in values.items():
            *tables, leaf = key.split(".")
            node: Any = data
            for name in tables:
                node = node.get(name) if isinstance(node, dict) else None
                if not isinstance(node, dict):
                    raise ScenarioError(f"{key}: {name!r} is not a table of the scenario")
            node[leaf] = value
        scenario = Scenario(config.validate(data), self.base_dir, self.name, self.source)
        scenario.scanner()
        scenario.scanner()
        scenario.robot()
        scenario.quality()
        scenario.coverage()
        return scenario

    def inputs(self) -> list[Path]:
        """The files this scenario reads: its own file and its part's mesh file."""
        files = [self.source] if self.source is not None else []
        if self.part_type == "mesh":
            files.append(self.base_dir / self.data["component"]["path"])
        if self.data["path"]["strategy"] == "program":
            files.append(self.base_dir / self.data["path"]["program"])
        return files

    def key(self, dotted: str) -> Any:
        """The resolved value of the dotted scenario key (e.g. ``"scanner.standoff_mm"``)."""
        config.resolve_key(dotted, self.part_type)
        node: Any = self.data
        for name in dotted.split("."):
            node = node[name]
        return copy.deepcopy(node)

    def cell_key(self) -> str:
        """Equal for scenarios whose MuJoCo cells (robot, scanner, part) are the same: the canonical
        JSON of every table that can change the cell."""
        return config.canonical_json(
            {t: v for t, v in self.data.items() if t not in config.CELL_FREE_TABLES}
            | {"base_dir": str(self.base_dir)}
        )

    def placement_keys(self) -> tuple[str, str | None]:
        """The keys that place this scenario's part: (position in mm, FANUC W, P, R in degrees or
        None where the part has no orientation)."""
        return config.PLACEMENT_KEYS[self.part_type]

    def placed(self, x_mm: float, y_mm: float, rz_deg: float = 0.0) -> dict[str, Any]:
        """The values (dotted keys) that move the part to (x, y) mm on the floor, its height kept,
        turned by ``rz_deg`` about the vertical from its pose here. A one-line error where the part
        has no orientation and ``rz_deg`` is not 0."""
        position_key, orientation_key = self.placement_keys()
        z = self.key(position_key)[2]
        values: dict[str, Any] = {position_key: [float(x_mm), float(y_mm), z]}
        if rz_deg:
            if orientation_key is None:
                raise ScenarioError(
                    f"{position_key}: a {self.part_type} part has no orientation to turn about z"
                )
            w, p, r = self.key(orientation_key)
            values[orientation_key] = [w, p, r + float(rz_deg)]
        return values

    # -- domain objects, SI --------------------------------------------------------------
    def world_from_part(self) -> np.ndarray:
        """The mesh part's pose in the world (4, 4)."""
        pose = self.data["component"]["pose"]
        return transforms.pose(
            transforms.rotation_from_wpr(*np.radians(pose["wpr_deg"])), np.array(pose["position_mm"]) * MM
        )

    def surface(self) -> Surface:
        c = self.data["component"]
        if self.part_type == "sphere":
            return _built(Sphere, lambda: Sphere(np.array(c["center_mm"]) * MM, c["radius_mm"] * MM))
        surface = _built(
            MeshSurface,
            lambda: MeshSurface.load(
                self.base_dir / c["path"],
                unit_scale=config.UNIT_SCALE[c["unit"]],
                world_from_part=self.world_from_part(),
                crease_angle=c["crease_angle_deg"] * DEG,
            ),
        )
        if not MIN_PART_SIZE <= surface.span <= MAX_PART_SIZE:
            raise ScenarioError(
                f"component.unit: the mesh spans {surface.span:.4g} m read as {c['unit']!r}; is the unit "
                f"right? (choices: {', '.join(config.UNIT_SCALE)}; parts must span "
                f"{MIN_PART_SIZE * 1e3:g} mm to {MAX_PART_SIZE:g} m)"
            )
        return surface

    def scanner(self) -> LaserLineScanner:
        s = self.data["scanner"]
        tracker = s["referencing"] == "tracker"

        def make() -> LaserLineScanner:
            errors = ErrorModel(
                noise=s["noise_mm"] * MM,
                noise_floor=s["noise_floor_mm"] * MM,
                depth_gain=s["noise_depth_gain"],
                dropout_incidence=s["dropout_incidence_deg"] * DEG,
                dropout_depth=s["dropout_depth"],
                edge_dropout=s["edge_dropout"],
                pose=PoseError(
                    referencing=s["referencing"],
                    drift=(s["tracker_error_mm"] if tracker else s["robot_error_mm"]) * MM,
                    jitter=(s["tracker_jitter_mm"] if tracker else s["robot_jitter_mm"]) * MM,
                    correlation=s["pose_correlation_mm"] * MM,
                ),
            )
            return LaserLineScanner(
                standoff=s["standoff_mm"] * MM,
                depth_of_field=tuple(np.array(s["depth_of_field_mm"]) * MM),
                stripe_length=s["stripe_length_mm"] * MM,
                points_per_line=s["points_per_line"],
                lines=s["lines"],
                crosses=s["crosses"],
                cross_spacing=s["cross_spacing_mm"] * MM,
                cross_angle=s["cross_angle_deg"] * DEG,
                frame_rate=s["frame_rate_hz"],
                max_incidence=s["max_incidence_deg"] * DEG,
                camera_positions=tuple(tuple(float(v) * MM for v in p) for p in s["camera_positions_mm"]),
                cameras_required=s["cameras"],
                errors=errors,
                seed=s["seed"],
            )

        robot = {} if tracker else {"drift": "scanner.robot_error_mm", "jitter": "scanner.robot_jitter_mm"}
        with _keys(LaserLineScanner, robot):
            return make()

    def specification(self) -> ScannerSpecification:
        """The scanner preset's specification (the figures its acceptance test checks), SI."""
        figures = config.preset(self.scanner_model).specification
        return ScannerSpecification(**{k.removesuffix("_mm"): v * MM for k, v in figures.items()})

    def robot(self) -> Robot:
        """The robot of ``[robot]``: a preset or a robot file, its limits with the scenario's
        overrides, its base in the world and the scanner's mount on its flange."""
        r = self.data["robot"]
        path = self.base_dir / r["file"] if r["file"] else None
        source = "robot.file" if path is not None else "robot.preset"
        overrides = RobotOverrides(
            limits=r["limits"],
            range_deg=r["range_deg"],
            speed_deg_s=r["speed_deg_s"],
            acceleration_deg_s2=r["acceleration_deg_s2"],
            jerk_deg_s3=r["jerk_deg_s3"],
            interference_deg=tuple(r["interference_deg"]),
            base_position_mm=tuple(r["base_position_mm"]),
            base_wpr_deg=tuple(r["base_wpr_deg"]),
            mount_position_mm=tuple(r["mount_position_mm"]),
            mount_wpr_deg=tuple(r["mount_wpr_deg"]),
        )
        try:
            robot = load_robot(r["preset"], path=path, overrides=overrides)
        except SpecError as exc:  # the field's head names the key, the rest which axis
            head, _, rest = exc.field.partition(".")
            key = source if head == "file" else SPEC_KEYS[Robot].get(head, f"robot.{head}")
            raise ScenarioError(f"{key}: {rest + ': ' if rest else ''}{exc.message}") from exc
        height = robot.beam_behind_flange(self.data["scanner"]["standoff_mm"] * MM)
        if height <= 0:
            key = "robot.mount_position_mm" if r["mount_position_mm"][2] <= 0 else "robot.mount_wpr_deg"
            raise ScenarioError(
                f"{key}: the mount puts the beam point {-height * 1e3:.1f} mm behind the flange "
                "(it must lie in front of it, along the flange's approach axis)"
            )
        return robot

    def checks(self) -> Checks:
        c = self.data["checks"]
        return Checks(
            **{k: v for k, v in c.items() if k != "max_hole_mm2"}, max_hole_area=c["max_hole_mm2"] * 1e-6
        )

    def quality(self) -> QualityLimits:
        t = self.data["target"]
        return _built(
            QualityLimits,
            lambda: QualityLimits(
                max_sigma=t["max_sigma_mm"] * MM,
                max_incidence=t["max_incidence_deg"] * DEG,
                max_depth_offset=t["max_depth_offset"],
            ),
        )

    def coverage(self) -> CoverageRule:
        t = self.data["target"]
        return _built(
            CoverageRule,
            lambda: CoverageRule(max_gap=t["max_gap_mm"] * MM, min_hole_area=t["min_hole_mm2"] * 1e-6),
        )

    def samples(self, surface: Surface, target: TargetCells, rule: CoverageRule) -> Samples:
        """The coverage samples of ``target`` on ``surface`` (this scenario's part)."""
        kind = Sphere if self.part_type == "sphere" else MeshSurface
        return _built(kind, lambda: Samples.of(target, rule.sample_spacing))

    @property
    def scanner_model(self) -> str:
        """The scanner preset's name (``scanner.model``)."""
        return self.data["scanner"]["model"]

    @property
    def part_type(self) -> str:
        return self.data["component"]["type"]

    def target(self, surface: Surface) -> TargetCells:
        """The target cells on ``surface`` (this scenario's part, as ``surface()`` built it)."""
        t = self.data["target"]
        if self.part_type == "sphere":
            return _built(
                Sphere,
                lambda: cast(Sphere, surface).target_cells(
                    t["cell_mm"] * MM,
                    beta_max=t["beta_max_deg"] * DEG,
                    beta_min=t["beta_min_deg"] * DEG,
                    alpha_range=tuple(np.array(t["alpha_range_deg"]) * DEG),
                ),
            )
        mesh = cast(MeshSurface, surface)
        world_from_part = self.world_from_part()
        box = np.array(t["box_mm"]) * MM if t["box_mm"] else None
        facing = None
        if np.linalg.norm(t["facing"]) > 0:
            facing = world_from_part[:3, :3] @ (np.array(t["facing"]) / np.linalg.norm(t["facing"]))
        return _built(
            MeshSurface,
            lambda: mesh.target_cells(
                t["cell_mm"] * MM,
                box=box,
                part_from_world=np.linalg.inv(world_from_part),
                facing=facing,
                facing_max=t["facing_max_deg"] * DEG,
                seed=t["seed"],
            ),
        )

    def waypoints(
        self, surface: Surface, scanner: LaserLineScanner, target: TargetCells,
        passes: passplan.PassPlan | None = None,
    ) -> paths.Waypoints:  # fmt: skip
        """The path's waypoints (refused, naming the key, where they or the scan's frames would
        exceed the limits of ``limits``); ``passes``: a plan made earlier (strategy planned)."""
        waypoints = _built(paths, lambda: self._strategy(surface, scanner, target, passes))
        p = self.data["path"]
        frames = float(waypoints.segment_lengths().sum()) / (p["speed_mm_s"] * MM / scanner.frame_rate)
        with _keys(paths):
            limits.check_count(
                frames + len(waypoints), limits.MAX_FRAMES, "frames", "the scan's frames",
                "scan faster, at a lower scanner.frame_rate_hz, or a shorter path",
            )  # fmt: skip
        return waypoints

    def pass_plan(
        self, surface: Surface, scanner: LaserLineScanner, target: TargetCells
    ) -> passplan.PassPlan:
        """The pass planner's plan (``[path] strategy = "planned"``) on this scenario's part, robot
        and scanner (builds a workcell for it); its waypoints are the path ``build`` gives."""
        p = self.data["path"]
        robot = self.robot()
        settings = _built(
            passplan,
            lambda: passplan.PlannerSettings(
                coverage_goal=p["coverage_goal"],
                headings=p["headings"],
                lanes_per_swath=p["lanes_per_swath"],
                tilt=p["tilt_deg"] * DEG,
                time_limit=p["time_limit_s"],
            ),
        )
        cell = Workcell.build(surface, scanner, robot)
        return _built(
            passplan,
            lambda: passplan.plan(
                surface, target, scanner, robot, cell, self.quality(), settings,
                max_gap=self.coverage().max_gap, speed=p["speed_mm_s"] * MM, max_tilt=p["max_tilt_deg"] * DEG,
                clearance=p["clearance_mm"] * MM, waypoint_spacing=p["waypoint_spacing_mm"] * MM,
            ),
        )  # fmt: skip

    def _strategy(
        self,
        surface: Surface,
        scanner: LaserLineScanner,
        target: TargetCells,
        passes: passplan.PassPlan | None,
    ) -> paths.Waypoints:
        p = self.data["path"]
        spacing = scanner.swath_width * (1.0 - p["overlap"])
        step = p["waypoint_spacing_mm"] * MM
        if p["strategy"] == "planned":
            return (passes or self.pass_plan(surface, scanner, target)).waypoints
        if p["strategy"] == "raster":
            margin = 0.5 * scanner.swath_width
            lo = target.centers.min(axis=0) - margin
            hi = target.centers.max(axis=0) + margin
            return paths.raster(
                surface,
                bounds=np.stack([lo, hi]),
                direction=np.array(p["direction"]),
                spacing=spacing,
                waypoint_spacing=step,
            )
        sphere = cast(Sphere, surface)  # config allows the sphere strategies on spheres only
        if p["strategy"] == "rings":
            return paths.rings(
                sphere,
                beta_max=p["beta_max_deg"] * DEG,
                spacing=spacing,
                swath=scanner.swath_width,
                waypoint_spacing=step,
            )
        if p["strategy"] == "meridians":
            return paths.meridians(
                sphere, beta_max=p["beta_max_deg"] * DEG, spacing=spacing, waypoint_spacing=step
            )
        return paths.sphere_waypoints(sphere, np.radians(np.array(p["waypoints_deg"])), waypoint_spacing=step)

    def program(self, robot: Robot, scanner: LaserLineScanner) -> program.Drive:
        """The motion of ``path.program`` (strategy = "program"), driven by ``robot``; a
        ``ProgramError`` ("file:line: message") where the program asks the impossible."""
        p = self.data["path"]
        uframes = {0: program.controller_world(robot)}
        if p["uframe"]:
            uframes[p["uframe"]] = program.user_frame(robot, [*p["uframe_position_mm"], *p["uframe_wpr_deg"]])
        cell = program.Cell(
            utool=p["utool"], uframes=uframes, laser=p["laser_output"], standoff=scanner.standoff,
            frame_rate=scanner.frame_rate,
        )  # fmt: skip
        path = self.base_dir / p["program"]
        if not path.is_file():
            raise ScenarioError(f"path.program: program file not found: {path}")
        loaded = program.load_program(path, robot=robot, cell=cell)
        drive = program.drive(loaded, robot=robot, cell=cell)
        with _keys(paths):
            limits.check_count(
                len(drive.trajectory.q), limits.MAX_FRAMES, "frames", "the program's frames",
                "a shorter program, or a lower scanner.frame_rate_hz",
            )  # fmt: skip
        return drive

    def build(self, *, passes: passplan.PassPlan | None = None) -> ScanJob:
        """The scan job of this scenario (reads the part's file and makes its target cells);
        ``passes``: the pass plan made earlier by ``pass_plan`` (strategy planned: not planned again)."""
        surface, scanner = self.surface(), self.scanner()
        target = self.target(surface)
        quality, coverage = self.quality(), self.coverage()
        samples = self.samples(surface, target, coverage)
        p = self.data["path"]
        robot = self.robot()
        drive = self.program(robot, scanner) if p["strategy"] == "program" else None
        return ScanJob(
            name=self.name,
            surface=surface,
            target=target,
            scanner=scanner,
            waypoints=drive.waypoints if drive else self.waypoints(surface, scanner, target, passes),
            robot=robot,
            clearance=p["clearance_mm"] * MM,
            speed=p["speed_mm_s"] * MM,
            max_tilt=p["max_tilt_deg"] * DEG,
            waypoint_spacing=p["waypoint_spacing_mm"] * MM,
            quality=quality,
            coverage=coverage,
            samples=samples,
            tolerance=self.data["target"]["tolerance_mm"] * MM,
            checks=self.checks(),
            document={"name": self.name, **self.data},
            program=drive,
        )


def load_scenario(path: str | Path | None = None, *, seed: int | None = None) -> Scenario:
    """Load and validate a scenario file (None: the embedded default); see :meth:`Scenario.load`."""
    return Scenario.load(path, seed=seed)
