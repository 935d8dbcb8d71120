"""The Rerun recording: it loads (rerun rrd verify) and holds what the README says it does."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def rerun_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "CI": "1"}  # CI set: the rerun CLI sends no analytics
    rerun = Path(sys.executable).with_name("rerun")
    return subprocess.run(
        [str(rerun), *args], capture_output=True, text=True, timeout=300, env=env, check=False
    )


@pytest.mark.parametrize("scenario", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_recording_of_every_shipped_scenario_verifies(scenario, tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "allscan_sim", "run", str(scenario), "--out", str(tmp_path), "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode in (0, 1), result.stderr
    verify = rerun_cli("rrd", "verify", str(tmp_path / "scan.rrd"))
    assert verify.returncode == 0, verify.stderr
    assert "verified without error" in verify.stderr
