"""``visc label --worker`` as a real process: SIGTERM stops it cleanly (exit 0)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path


def test_sigterm_stops_the_worker_process_cleanly(tmp_path: Path) -> None:
    env = {**os.environ, "VISC_LOG_FORMAT": "json"}
    cmd = [sys.executable, "-m", "visc", "--data-dir", str(tmp_path), "label", "--worker"]
    proc = subprocess.Popen(
        [*cmd, "--worker-id", "w-sig", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stderr is not None
        for line in proc.stderr:  # wait for the start event, not for a time
            if "label_worker_start" in line:
                break
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0
    counts = json.loads(out)
    assert counts["worker_id"] == "w-sig"
    assert counts["done"] == 0
