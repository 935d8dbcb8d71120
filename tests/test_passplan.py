"""The pass planner (``[path] strategy = "planned"``): its paths reach the coverage goal as
``allscan run`` measures it, on the sphere and on a mesh part; its keys' bad values are refused."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import SCENARIOS
from test_validation import assert_clean_failure, run_cli

from allscan_sim import passplan, pipeline
from allscan_sim.errors import SpecError
from allscan_sim.scenario import Scenario

# The coarse scanner (400 rays a frame) at 200 mm/s keeps these runs short.
FAST = {"scanner.model": "coarse", "path.speed_mm_s": 200.0, "path.headings": 2}


def planned_run(scenario: Scenario):
    surface, scanner = scenario.surface(), scenario.scanner()
    target = scenario.target(surface)
    plan = scenario.pass_plan(surface, scanner, target)
    job = scenario.build(passes=plan)
    return plan, job, pipeline.run(job)


@pytest.fixture(scope="module")
def sphere_run():
    scenario = Scenario.load(None).with_values(
        {**FAST, "path.strategy": "planned", "path.coverage_goal": 0.97, "target.beta_max_deg": 25.0}
    )
    return planned_run(scenario)


@pytest.fixture(scope="module")
def bracket_run():
    scenario = Scenario.load(SCENARIOS / "mesh_bracket.toml").with_values(
        {**FAST, "path.coverage_goal": 0.95}
    )
    return planned_run(scenario)


@pytest.mark.parametrize("case", ["sphere_run", "bracket_run"])
def test_the_planned_path_reaches_its_coverage_goal(case, request):
    plan, job, run = request.getfixturevalue(case)
    goal = job.document["path"]["coverage_goal"]
    assert plan.coverage >= goal * (1 - 1e-6)  # the planner's own estimate
    # What the run measures (samples half as far apart, other noise draws): within 1 % of it.
    assert run.metrics.coverage >= goal - 0.01, (run.metrics.coverage, plan.coverage)
    assert run.metrics.coverage >= job.checks.min_coverage
    assert run.metrics.collisions.frames == 0
    assert len(plan.order) == len(np.unique(job.waypoints.pass_index))


def test_the_plan_is_a_set_cover_of_evaluated_candidates(sphere_run):
    plan, _, _ = sphere_run
    assert plan.cover.method in ("milp", "greedy")
    assert 0 < len(plan.order) <= len(plan.candidates)
    assert plan.cover.cost >= plan.cover.bound - 1e-9 or not np.isfinite(plan.cover.bound)
    assert plan.achievable >= plan.coverage
    assert set(plan.seconds) == {"candidates", "evaluate", "select", "order"}


def test_parallel_passes_on_the_sphere_alternate_directions(sphere_run):
    plan, _, _ = sphere_run
    assert len(plan.order) >= 2 and set(plan.direction.tolist()) == {0, 1}


def test_reversed_passes_are_scanned_backwards(bracket_run):
    plan, job, _ = bracket_run
    w = job.waypoints
    for k, (j, d) in enumerate(zip(plan.order, plan.direction, strict=True)):
        mine = w.points[w.pass_index == k]
        source = plan.candidates[j].waypoints.points
        np.testing.assert_array_equal(mine, source[::-1] if d else source)


def test_links_estimate_the_runs_travel_within_a_factor(sphere_run):
    plan, _, run = sphere_run
    assert 0.5 * run.metrics.travel_time_s <= plan.travel_time <= 2.0 * run.metrics.travel_time_s


BAD_PLANNED = [
    ("coverage_goal = 0", r"path.coverage_goal: must be > 0 and <= 1, got 0"),
    ("coverage_goal = 1.5", r"path.coverage_goal: must be > 0 and <= 1, got 1.5"),
    ("headings = 0", r"path.headings: must be >= 1 and <= 36, got 0"),
    ("headings = 2.5", r"path.headings: expected an integer, got 2.5"),
    ("lanes_per_swath = 9", r"path.lanes_per_swath: must be >= 1 and <= 8, got 9"),
    ("tilt_deg = 70", r"path.tilt_deg: must be >= 0 and <= 60, got 70"),
    ("time_limit_s = 0", r"path.time_limit_s: must be > 0 and <= 600, got 0"),
    ("strategy = 'planed'", r"path.strategy: .*'planed'.*planned"),
]


@pytest.mark.parametrize(
    ("line", "message"), BAD_PLANNED, ids=[b[0].split()[0] + str(i) for i, b in enumerate(BAD_PLANNED)]
)
def test_bad_planner_keys_exit_2_with_one_line(line, message, tmp_path, capsys):
    scenario = tmp_path / "bad.toml"
    scenario.write_text(
        f"[path]\nstrategy = 'planned'\n{line}\n" if "strategy" not in line else f"[path]\n{line}\n"
    )
    out = tmp_path / "out"
    code, err = run_cli(["run", str(scenario), "--out", str(out)], capsys)
    assert_clean_failure(code, err, out, message)


def test_settings_refuse_values_outside_their_range():
    with pytest.raises(SpecError, match="headings"):
        passplan.PlannerSettings(headings=0)
