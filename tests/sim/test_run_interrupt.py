"""Ctrl-C on ``pug run``: the summary says it was interrupted, the children are stopped, exit 130."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.schema_util import validate

PUG = [sys.executable, "-m", "pug_agent.cli"]


def test_sigint_reports_the_interrupt_and_exits_130(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [*PUG, "run", "--json", "--out", str(tmp_path), "--timeout", "60", "-v"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    pids: dict[str, int] = {}
    try:
        # with --json the progress is not printed; the children's start is logged at INFO (-v) on stderr
        for line in proc.stderr:  # bounded: pug run ends by its timeout
            m = re.search(r"started (\w+) \(pid (\d+)\)", line)
            if m:
                pids[m.group(1)] = int(m.group(2))
            if "sim" in pids:
                break
        assert set(pids) == {"logger", "agent", "sim"}
        proc.send_signal(signal.SIGINT)  # pug run's own PID, as Ctrl-C in its terminal
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 130, err
    assert "pug run: interrupted by SIGINT" in err and "Traceback" not in err
    result = json.loads(out)
    validate(result, "cli/run.json")
    assert result["interrupted"] == "SIGINT" and result["finished"] is False
    for pid in pids.values():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # stopped and waited for
