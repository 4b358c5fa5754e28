"""The topic catalog is the ICD's, and the only place a topic name is spelt."""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from msgs_py import convert
from msgs_py.topics import (CATALOG, CLOCK_QOS, CONTROL_MODE, DATA_QOS, LATCHED_QOS,
                            qos_disagreement, qos_for_publishers)

REPO = Path(__file__).resolve().parents[1]
# The ICD lives in the shared design folder beside the repository (as in CI).
ICD = Path(os.environ.get("FREEFLYER_ICD", REPO.parent / "shared" / "design" / "ICD.md"))


def icd_topics() -> dict[str, str]:
    """name -> pkg/Type from the ICD's public topic table."""
    rows = re.findall(r"^\| `(/[^`]+)` \| ([\w_]+/\w+) \|", ICD.read_text(), re.MULTILINE)
    assert len(rows) >= 20, f"could not read the topic table of {ICD}"
    return dict(rows)


@pytest.mark.skipif(not ICD.exists(), reason=f"no ICD at {ICD} (set FREEFLYER_ICD)")
def test_public_topics_are_exactly_the_icd():
    public = {t.name: t.type_name.replace("/msg/", "/") for t in CATALOG.values() if t.public}
    assert public == icd_topics()


def test_qos_follows_the_icd():
    assert CATALOG["/clock"].qos == CLOCK_QOS
    assert CONTROL_MODE.qos == LATCHED_QOS and CONTROL_MODE.rate_hz is None
    assert all(t.producer and t.content for t in CATALOG.values())


def test_no_topic_name_is_spelt_outside_the_catalog():
    pattern = re.compile(r"""["'](/(?:clock|truth|sensors|estimation|observer|control|"""
                         r"""actuators|diagnostics)\b[^"']*)["']""")
    offenders = []
    for package in ("nodes", "msgs_py", "sim_bridge", "tools", "bench"):
        for path in (REPO / package).rglob("*.py"):
            if path.name == "topics.py" and path.parent.name == "msgs_py":
                continue
            for lineno, line in enumerate(path.read_text().splitlines(), start=1):
                if pattern.search(line):
                    offenders.append(f"{path.relative_to(REPO)}:{lineno}: {line.strip()}")
    assert not offenders, "topic names outside msgs_py/topics.py:\n" + "\n".join(offenders)


# ------------------------------------------------------------------ conversions
@pytest.mark.parametrize("offered, reliable, latched, given_up", [
    ([DATA_QOS, DATA_QOS], True, False, ""),
    ([LATCHED_QOS], True, True, ""),
    ([LATCHED_QOS, DATA_QOS], True, False, "transient local"),
    ([CLOCK_QOS, DATA_QOS], False, False, "reliable"),
    ([CLOCK_QOS, LATCHED_QOS], False, False, "reliable: best effort; some but not all "
                                             "publishers are transient local"),
    ([], False, False, ""),
])
def test_a_subscriber_qos_matches_every_publisher(offered, reliable, latched, given_up):
    """rosbag2's rule (``adapt_request_to_offers``), used by the recorder, echo and replay:
    reliable / transient local only if every publisher is; what a mix gives up is said."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    qos = qos_for_publishers(offered, depth=7)
    assert qos.depth == 7
    assert (qos.reliability == ReliabilityPolicy.RELIABLE) == reliable
    assert (qos.durability == DurabilityPolicy.TRANSIENT_LOCAL) == latched
    assert (given_up in qos_disagreement(offered)) and bool(qos_disagreement(offered)) == \
        bool(given_up)


def test_quaternion_order_round_trip_matches_pinocchio_storage():
    import pinocchio as pin
    rng = np.random.default_rng(3)
    for _ in range(20):
        q_xyzw = rng.normal(size=4)
        q_xyzw /= np.linalg.norm(q_xyzw)
        msg = convert.quaternion_msg(123, "world", q_xyzw)
        assert (msg.quaternion.x, msg.quaternion.w) == (q_xyzw[0], q_xyzw[3])
        back = convert.quaternion_array(msg.quaternion)
        assert np.allclose(back, q_xyzw)
        # Pinocchio's free-flyer q[3:7] is (x, y, z, w): the same rotation.
        R = pin.Quaternion(q_xyzw[3], *q_xyzw[:3]).toRotationMatrix()
        cfg = np.concatenate([np.zeros(3), back])
        assert np.allclose(pin.XYZQUATToSE3(cfg).rotation, R)


def test_stamp_round_trip_is_exact_in_nanoseconds():
    for ns in (0, 5_000_000, 1_999_999_999, 123_456_789_012_345):
        assert convert.stamp_ns(convert.stamp(ns)) == ns


def test_joint_state_reader_orders_by_name_and_rejects_bad_messages():
    names = ["joint_1", "joint_2", "joint_3"]
    msg = convert.joint_state_msg(0, ["joint_3", "joint_1", "joint_2"], effort=[3.0, 1.0, 2.0])
    (effort,) = convert.joint_state_arrays(msg, names, ("effort",), "/t")
    assert effort.tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(convert.MessageError, match="/t: expected names"):
        convert.joint_state_arrays(convert.joint_state_msg(0, names[:2], effort=[1.0, 2.0]),
                                   names, ("effort",), "/t")
    with pytest.raises(convert.MessageError, match="/t: velocity has 0 values"):
        convert.joint_state_arrays(msg, names, ("velocity",), "/t")
    nan = convert.joint_state_msg(0, names, effort=[1.0, float("nan"), 2.0])
    with pytest.raises(convert.MessageError, match="non-finite"):
        convert.joint_state_arrays(nan, names, ("effort",), "/t")


# ------------------------------------------------------------------ namespaces
def test_catalog_names_are_relative_and_resolve_to_the_icd_names_in_the_default_namespace():
    for t in CATALOG.values():
        assert not t.relative.startswith("/") and t.resolved() == t.name == "/" + t.relative
        assert t.resolved("/robot2") == "/robot2" + t.name


@pytest.mark.parametrize("name, namespace, inside", [
    ("/robot2/clock", "/robot2", "/clock"), ("/clock", "/", "/clock"),
    ("/robot2/clock", "/robot3", None), ("/robot20/clock", "/robot2", None)])
def test_a_name_is_stripped_of_its_namespace_only_if_it_lies_in_it(name, namespace, inside):
    from msgs_py import names
    assert names.strip(name, namespace) == inside
    if inside is not None:
        assert names.resolve(inside, namespace) == name


def test_another_robots_catalog_topics_are_foreign_and_rosout_is_nobodys():
    from msgs_py import names
    assert names.foreign("/robot2/truth/com", "/", CATALOG)
    assert names.foreign("/truth/com", "/robot2", CATALOG)
    assert not names.foreign("/robot2/truth/com", "/robot2", CATALOG)
    assert not names.foreign("/truth/com", "/", CATALOG)
    assert not names.foreign("/rosout", "/robot2", CATALOG)
    assert names.namespace_of(["/rosout", "/a/b/clock", "/a/b/truth/com"], CATALOG) == "/a/b"
    assert names.namespace_of(["/rosout"], CATALOG) is None


@pytest.mark.parametrize("bad", ["robot2", "/robot2/", "/2robot", "/ro-bot", "//r"])
def test_a_bad_namespace_is_refused_with_its_name(bad):
    from msgs_py import names
    with pytest.raises(names.NamespaceError, match=re.escape(repr(bad))):
        names.check_namespace(bad)
