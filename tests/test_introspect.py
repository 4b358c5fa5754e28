"""Run-time message introspection used by echo, replay and the analysis."""
from __future__ import annotations

import numpy as np
import pytest

from msgs_py.convert import joint_state_msg, odometry_msg
from msgs_py.introspect import flatten, get_field, message_class, to_data
from msgs_py.topics import CATALOG


def test_every_catalog_type_resolves_from_its_name():
    for topic in CATALOG.values():
        assert message_class(topic.type_name) is topic.type
    assert message_class("geometry_msgs/PointStamped").__name__ == "PointStamped"
    with pytest.raises(ValueError, match="unknown message type 'nope/msg/X'"):
        message_class("nope/msg/X")
    with pytest.raises(ValueError, match="not a message type"):
        message_class("geometry_msgs")


def test_to_data_field_paths_and_flatten():
    msg = odometry_msg(1_500_000_000, np.array([1.0, 2.0, 3.0]), np.array([0, 0, 0, 1.0]),
                       np.array([0.1, 0.2, 0.3]), np.zeros(3))
    data = to_data(msg)
    assert list(data)[:2] == ["header", "child_frame_id"]
    assert data["header"]["stamp"] == {"sec": 1, "nanosec": 500_000_000}
    assert get_field(msg, "pose.pose.position.y") == 2.0
    assert get_field(msg, "pose.covariance.35") == 0.0
    with pytest.raises(KeyError, match="no 'speed'"):
        get_field(msg, "twist.speed")
    js = joint_state_msg(0, ["a", "b"], position=[0.5, -0.5])
    flat = flatten(to_data(js))
    assert flat["position.1"] == -0.5 and flat["name.0"] == "a"
