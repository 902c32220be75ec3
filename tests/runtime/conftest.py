from __future__ import annotations

import pytest


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "live: starts pug daemons as child processes on loopback Zenoh (bounded, a few seconds each)",
    )
