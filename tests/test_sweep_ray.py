"""sma-gym sweep on an embedded local Ray instance gives the serial run's metrics (needs Ray;
the cluster, a killed worker and --resume are .ci/ray_smoke.sh's)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from test_sweep import TINY_EVALUATE

pytest.importorskip("ray")  # in the [distributed] extra


@pytest.mark.slow  # Ray starts in ≈ 15 s
def test_embedded_ray_equals_serial(tmp_path):
    spec = tmp_path / "spec.yml"
    spec.write_text(
        yaml.safe_dump({"name": "r", "evaluate": {**TINY_EVALUATE, "controllers": ["pid", "lqr"]}})
    )
    env = {**os.environ, "HOME": str(tmp_path)}  # Ray's token goes to $HOME/.ray, this test's own
    for flags, out in ((["--serial"], "serial"), (["--max-concurrent", "2"], "ray")):
        command = [
            sys.executable,
            "-m",
            "training.cli",
            "sweep",
            str(spec),
            "--out",
            str(tmp_path / out),
            *flags,
        ]
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stdout + done.stderr
    assert "on an embedded local Ray instance" in done.stdout
    names = sorted(p.parent.name for p in (tmp_path / "serial").glob("*/metrics.json"))
    assert len(names) == 8
    for name in names:
        a, b = (json.loads((tmp_path / d / name / "metrics.json").read_text()) for d in ("serial", "ray"))
        assert a["metrics"] == b["metrics"], name
    assert (Path(tmp_path) / ".ray" / "auth_token").is_file()  # token authentication was on
