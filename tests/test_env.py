"""The dm_env scan-planning environment: dm_env conformance (its own test mixin), determinism,
rewards and penalties, episode ends, the fixed path replayed as actions, recording, the script."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from absl.testing import absltest
from dm_env import test_utils
from helpers import ROOT, workcell_with_boxes

from allscan_sim import config, outputs, pipeline, record
from allscan_sim.cloud import xyz
from allscan_sim.env import MOVE_STATUSES, PASS_ACTION, VIEW_ACTION, ScanEnv, path_actions
from allscan_sim.raycast import REJECT_REASONS, RayCaster
from allscan_sim.scenario import Scenario

# The default sphere with a coarse scanner and coarse cells, so that a step costs little.
SMALL = """
[component]
type = "sphere"
[path]
speed_mm_s = 200.0
[scanner]
points_per_line = 20
frame_rate_hz = 10.0
[target]
cell_mm = 80.0
max_gap_mm = 20.0
"""
FAR_SIDE = [0.0, 0.9, 0.0, 0.0, 0.0]  # alpha 0, beta 52 deg, untilted: out of the arm's reach


@pytest.fixture(scope="module")
def small_scenario(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scenario") / "small.toml"
    path.write_text(SMALL)
    return path


def small_env(mode: str = "pass", **options) -> ScanEnv:
    return ScanEnv(Scenario(config.parse(SMALL), ROOT, "small"), mode=mode, **options)


def random_actions(env: ScanEnv, count: int, seed: int) -> list[np.ndarray]:
    """Actions from target cells, in random directions (passes up to 0.2 m)."""
    rng = np.random.default_rng(seed)
    spec = env.action_spec()
    cells = env.cell_coordinates[rng.integers(len(env.cell_coordinates), size=count)]
    actions = rng.uniform(spec.minimum, spec.maximum, size=(count, len(spec.minimum)))
    actions[:, :2] = cells
    actions[:, 2] *= rng.random(count) < 0.3  # mostly untilted
    if env.mode == "pass":
        actions[:, 6] = rng.uniform(0.0, 0.2, count)
    return list(actions)


class TestViewModeConformance(test_utils.EnvironmentTestMixin, absltest.TestCase):
    def make_object_under_test(self):
        return small_env("view", max_steps=6)

    def make_action_sequence(self):
        yield from random_actions(self.environment, 15, seed=1)


class TestPassModeConformance(test_utils.EnvironmentTestMixin, absltest.TestCase):
    def make_object_under_test(self):
        return small_env("pass", max_steps=6)

    def make_action_sequence(self):
        yield from [FAR_SIDE + [0.0, 0.1], *random_actions(self.environment, 14, seed=2)]


def test_specs_declare_shapes_dtypes_and_bounds():
    env = small_env("pass")
    spec = env.action_spec()
    assert spec.shape == (7,) and spec.dtype == np.float64
    assert spec.name == "action: " + ", ".join(PASS_ACTION)
    np.testing.assert_allclose(spec.maximum[2], env.job.max_tilt)  # tilt within the path's limit
    view = small_env("view").action_spec()
    assert view.shape == (5,) and view.name == "action: " + ", ".join(VIEW_ACTION)
    obs = env.observation_spec()
    assert obs["coverage_map"].shape == (len(env.target),) and obs["coverage_map"].dtype == np.float32
    assert obs["joints"].shape == (6,) and obs["scanner_pose"].shape == (7,)
    assert obs["frame_rejected"].shape == (len(REJECT_REASONS),) and obs["time"].dtype == np.float64
    first = env.reset()
    assert first.observation["coverage"] == 0.0 and first.observation["time"] == 0.0


def trace(env: ScanEnv, actions) -> list:
    out = [env.reset()]
    out += [env.step(a) for a in actions]
    return out


def assert_same_steps(a: list, b: list) -> None:
    for x, y in zip(a, b, strict=True):
        assert x.step_type == y.step_type and x.reward == y.reward and x.discount == y.discount
        for key in x.observation:
            np.testing.assert_array_equal(x.observation[key], y.observation[key], err_msg=key)


def test_same_actions_give_the_same_episode_and_reset_restores_everything():
    env = small_env("pass", coverage_goal=1.0)
    actions = random_actions(env, 8, seed=3)
    first = trace(env, actions)
    assert env.time > 0 and env.coverage > 0
    again = trace(env, actions)  # after reset() on the same environment
    other = trace(small_env("pass", coverage_goal=1.0), actions)  # a fresh one
    assert_same_steps(first, again)
    assert_same_steps(first, other)
    reset = env.reset().observation
    np.testing.assert_array_equal(reset["joints"], first[0].observation["joints"])
    assert reset["coverage_map"].sum() == 0 and env.frame == 0 and env.steps == 0


def test_another_seed_changes_the_noise_only():
    envs = small_env(), small_env(seed=7)
    actions = random_actions(envs[0], 3, seed=4)
    a, b = (trace(env, actions) for env in envs)
    np.testing.assert_array_equal(a[-1].observation["joints"], b[-1].observation["joints"])
    assert a[-1].observation["time"] == b[-1].observation["time"]
    clouds = [xyz(env.episode_run().cloud) for env in envs]
    assert clouds[0].shape == clouds[1].shape and not np.array_equal(*clouds)
    np.testing.assert_allclose(*clouds, atol=1e-3)  # noise of 25 µm, truncated at 4 sigma / cos


def test_preview_gives_the_step_reward_and_leaves_the_state():
    env = small_env("pass", coverage_goal=1.0)
    env.reset()
    for action in random_actions(env, 4, seed=5):
        before = (env.q.copy(), env.sampler.sampled_at.copy(), env.time, env.frame)
        preview = env.preview(action)
        np.testing.assert_array_equal(env.q, before[0])
        np.testing.assert_array_equal(env.sampler.sampled_at, before[1])
        assert (env.time, env.frame) == before[2:]
        step = env.step(action)
        assert step.reward == preview.reward and env.last == preview


def test_reward_is_new_area_minus_time_cost():
    env = small_env("view", coverage_goal=1.0, time_cost=1e-3)
    env.reset()
    view = [np.pi, 0.0, 0.0, 0.0, 0.0]  # the pole
    step = env.step(view)
    last = env.last
    assert last.status == "ok" and last.new_area > 0 and last.seconds > 0
    assert step.reward == pytest.approx(last.new_area - 1e-3 * last.seconds)
    # From a reset, the new area is all the coverage: the sampled area; and, cell by cell, the
    # map's fractions of the cells' areas (to the samples' discretisation: 10 mm, cells 80 mm).
    assert last.new_area == pytest.approx(step.observation["coverage"] * env.samples.area)
    assert last.new_area == pytest.approx(float(step.observation["coverage_map"] @ env.cell_areas), rel=0.05)
    assert step.observation["frame_points"] > 0 and step.observation["step_points"] > 0
    assert (
        step.observation["frame_rejected"].sum() + step.observation["frame_points"]
        == env.scanner.rays_per_frame
    )
    again = env.step(view)  # the same view again: only the noise moves, about nothing new
    assert env.last.new_area < 1e-3 * last.new_area
    assert again.reward == pytest.approx(env.last.new_area - 1e-3 / env.scanner.frame_rate)


BLOCKED = [0.0, 0.35, 0.0, 0.0, 0.0]  # alpha 0, beta 20 deg: a plate sits where the scanner must be


def blocked(env: ScanEnv) -> ScanEnv:
    """``env`` with a plate where the scanner must be for the view BLOCKED (any configuration)."""
    normal = env.surface.normal(BLOCKED[0], BLOCKED[1])
    place = env.surface.point(BLOCKED[0], BLOCKED[1]) + (env.scanner.standoff + 0.15) * normal
    env.cell = workcell_with_boxes(env.surface, env.scanner, [(place, [0.12, 0.12, 0.02])])
    env.caster = RayCaster(env.cell, env.scanner)
    return env


@pytest.mark.parametrize(
    ("mode", "action", "status"),
    [
        ("view", FAR_SIDE, "unreachable"),
        ("view", BLOCKED, "collision"),
        ("pass", FAR_SIDE + [0, 0.1], "unreachable"),
    ],
)
def test_refused_moves_leave_the_robot_and_cost_the_penalty(mode, action, status):
    env = small_env(mode, penalty=0.01)
    if status == "collision":
        blocked(env)
    env.reset()
    before = env.step([np.pi, 0.0, 0.0, 0.0, 0.0] + ([0.0, 0.0] if mode == "pass" else [])).observation
    step = env.step(action)
    assert env.last.status == status and step.reward == -0.01
    assert step.observation["move_status"] == MOVE_STATUSES.index(status)
    np.testing.assert_array_equal(step.observation["joints"], before["joints"])
    assert step.observation["time"] == before["time"] and step.observation["step_points"] == 0
    np.testing.assert_array_equal(step.observation["coverage_map"], before["coverage_map"])
    assert (env.unreachable_moves, env.collision_moves) == ((1, 0) if status == "unreachable" else (0, 1))
    assert env.reachable(action) == (status == "collision")  # IK alone sees no contact


def test_episode_ends_at_the_coverage_goal_with_discount_zero():
    env = small_env("view", coverage_goal=0.01)
    env.reset()
    step = env.step([np.pi, 0.0, 0.0, 0.0, 0.0])
    assert step.last() and step.discount == 0.0 and step.observation["coverage"] >= 0.01
    assert env.step([0.0] * 5).first()  # stepping after LAST starts a new episode


def test_episode_truncates_at_the_time_budget_and_the_step_limit():
    env = small_env("view", coverage_goal=1.0, time_budget=0.2)
    env.reset()
    step = env.step([np.pi, 0.0, 0.0, 0.0, 0.0])  # 0.3 s of link and scan
    assert step.last() and step.discount == 1.0
    env = small_env("view", coverage_goal=1.0, max_steps=2)
    env.reset()
    assert env.step(FAR_SIDE).mid()  # a refused step counts too
    step = env.step(FAR_SIDE)
    assert step.last() and step.discount == 1.0


def test_replaying_the_default_path_as_actions_reproduces_its_coverage():
    """The fixed path replayed pass by pass covers the same and scans the same length; its
    passes meet at corners (each is a chord between two waypoints), where the joints' limited
    accelerations slow it down, so it takes longer than the fixed path, which turns smoothly."""
    # The coarse scanner (30 Hz): each pass action scans whole frames from its start, so at the
    # thesis scanner's 12 Hz the replay's scan time exceeds the path's by a fifth (README).
    scenario = Scenario.load(None).with_values({"scanner.model": "coarse"})
    fixed = pipeline.run(scenario.build()).metrics
    env = ScanEnv(scenario, mode="pass", coverage_goal=1.0)
    env.reset()
    actions = path_actions(env)
    for action in actions:
        env.step(action)
    assert abs(env.coverage - fixed.coverage) <= 0.01
    assert env.unreachable_moves == 0 and env.collision_moves == 0
    replay = env.episode_run().metrics
    assert replay.path_length_mm == pytest.approx(fixed.path_length_mm, rel=0.05)
    assert env.summary()["scan_time_s"] > fixed.scan_time_s
    assert replay.collisions.frames == 0


def test_an_episode_records_to_rerun_and_writes_the_run_outputs(tmp_path):
    from rerun.chunk import RrdReader

    env = small_env("pass", coverage_goal=1.0, keep_hits=True)
    env.reset()
    for action in [FAR_SIDE + [0.0, 0.1], *random_actions(env, 5, seed=8)]:
        env.step(action)
    record.write_recording(tmp_path / "episode.rrd", env.episode_run())
    entities = {chunk.entity_path for chunk in RrdReader(tmp_path / "episode.rrd").stream()}
    assert {"/world/cloud", "/world/part", "/world/waypoints", "/plots/coverage/coverage"} <= entities
    run = env.episode_run()
    assert run.metrics.environment == env.summary()
    out = tmp_path / "out"
    out.mkdir()
    outputs.write_run(run, out, staging=tmp_path)
    metrics = json.loads((out / "metrics.json").read_text())["metrics"]
    assert metrics["coverage"] == pytest.approx(env.coverage)
    assert metrics["points"] == env.summary()["points"] and metrics["frames"] == env.frame
    for key in ("scan_time_s", "travel_time_s"):  # the environment times its moves as the run does
        assert metrics[key] == pytest.approx(env.summary()[key], abs=1e-3)
    assert metrics["waypoints"]["unreachable"] > 0  # the refused far-side pass


def test_a_mesh_part_is_driven_by_world_xy():
    env = ScanEnv(ROOT / "scenarios" / "mesh_hub.toml", mode="pass", coverage_goal=1.0)
    env.reset()
    x, y = env.cell_coordinates[np.argmin(np.linalg.norm(env.cell_coordinates - [1.7, 0.0], axis=1))]
    step = env.step([x, y, 0.0, 0.0, 0.0, np.pi / 2, 0.05])
    assert env.last.status == "ok" and step.observation["step_points"] > 0
    lo = env.action_spec().minimum
    env.step([lo[0], lo[1], 0.0, 0.0, 0.0, 0.0, 0.0])  # a corner of the box: off the part
    assert env.last.reason == "off_part"


def test_plan_baselines_script_runs_both_planners_on_a_small_case(small_scenario, tmp_path):
    script = ROOT / "scripts" / "plan_baselines.py"
    command = [sys.executable, str(script), str(small_scenario), "--candidates", "3", "--max-steps", "3"]
    result = subprocess.run(
        [*command, "--json", str(tmp_path / "r.json")],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "| greedy |" in result.stdout and "| rings |" in result.stdout
    rows = json.loads((tmp_path / "r.json").read_text())
    assert rows["greedy"]["steps"] == 3 and rows["rings"]["coverage"] > 0
    bench = subprocess.run(
        [*command, "--bench", "--bench-steps", "5"], capture_output=True, text=True, timeout=300, check=False
    )
    assert bench.returncode == 0, bench.stderr
    assert "| view |" in bench.stdout and "| pass |" in bench.stdout


def test_actions_are_checked_and_clipped_to_the_spec():
    env = small_env("view", coverage_goal=1.0)
    env.reset()
    with pytest.raises(ValueError, match=r"action: shape \(7,\), expected \(5,\) \(view mode\)"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="is not finite"):
        env.step([np.nan, 0.0, 0.0, 0.0, 0.0])
    assert env.preview([np.pi, -1.0, 0.0, 0.0, 0.0]) == env.preview([np.pi, 0.0, 0.0, 0.0, 0.0])
