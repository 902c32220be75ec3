"""Zenoh over loopback: config from flags, and a sample through two sessions in one process."""

from __future__ import annotations

import argparse
import json
import threading

import pytest
import zenoh

from pug_agent.transport.codec import ControlMsg, decode, encode
from pug_agent.transport.session import (
    add_zenoh_args,
    config_from_args,
    endpoint,
    free_tcp_port,
    loopback_config,
    wait_matched,
)
from pug_agent.transport.topics import Topics


def _parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    return p.parse_args(argv)


def test_flags_to_config() -> None:
    argv = "--mode peer --listen tcp/127.0.0.1:7001 --connect tcp/127.0.0.1:7002"
    argv += " --connect tcp/127.0.0.1:7003 --no-multicast-scouting --cfg transport/link/tx/lease:2000"
    args = _parse(argv.split())
    conf = config_from_args(args)
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7001"]
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7002", "tcp/127.0.0.1:7003"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 2000


def test_bad_cfg_is_value_error() -> None:
    with pytest.raises(ValueError, match="KEY:VALUE"):
        config_from_args(_parse(["--cfg", "nonsense"]))
    with pytest.raises(ValueError, match="zenoh configuration"):
        config_from_args(_parse(["--cfg", "no/such/path:1"]))


def test_loopback_pub_sub() -> None:
    port = free_tcp_port()
    topics = Topics("R1")
    got: list[bytes] = []
    arrived = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        got.append(sample.payload.to_bytes())
        arrived.set()

    with (
        zenoh.open(loopback_config([endpoint(port)], [])) as a,
        zenoh.open(loopback_config([], [endpoint(port)])) as b,
    ):
        sub = a.declare_subscriber(topics.control, on_sample)
        pub = b.declare_publisher(topics.control)
        assert wait_matched(pub)
        msg = ControlMsg(0, 1.0, "R1", {"move-rate": 0.2}, publisher="test-1")
        pub.put(encode(msg))
        assert arrived.wait(5.0)
        assert decode("control", got[0]) == msg
        sub.undeclare()
