"""benchmarks/gpu_check.py runs on the CPU at tiny sizes in CI, so the GPU check cannot rot."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_gpu_check_runs_on_the_cpu_and_prints_its_tables(tmp_path):
    out = tmp_path / "check.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    cmd = [sys.executable, str(ROOT / "benchmarks" / "gpu_check.py"), "--device", "cpu", "--tiny", "--runs", "1"]
    done = subprocess.run([*cmd, "--json", str(out)], capture_output=True, text=True, timeout=900, env=env)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    text = done.stdout
    for title in ("## agreement with the CPU at 24²", "## big-buffer edge cases", "## timings at 64²"):
        assert title in text
    assert text.rstrip().endswith("# all checks passed")
    report = json.loads(out.read_text())
    assert len(report["agreement"]) >= 20 and all(r["ok"] for r in report["agreement"])
    edges = {r["case"]: r for r in report["edges"]}
    assert "2,147,483,648 elements" in edges["psea 2048² × 512 slices"]["result"]
    assert all(r["wall_ms"] is not None for r in report["timings"])  # every renderer timed without an error


def test_gpu_check_refuses_a_device_that_is_not_there():
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    cmd = [sys.executable, str(ROOT / "benchmarks" / "gpu_check.py"), "--device", "cuda:99", "--tiny"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 2 and "device 'cuda:99' is not available" in done.stderr
