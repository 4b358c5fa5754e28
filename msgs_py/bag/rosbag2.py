"""What rosbag2 (Jazzy, metadata version 9) adds to an MCAP file, as YAML.

* The channel metadata ``offered_qos_profiles``: the publishers' QoS, one
  mapping per profile, policies as lower-case names, durations ``{sec, nsec}``.
* The ``rosbag2`` Metadata record, key ``serialized_metadata``: the bag's
  ``BagMetadata``; a rosbag2 directory holds the same as ``metadata.yaml``,
  under ``rosbag2_bagfile_information``.

rosbag2 writes these with yaml-cpp, we with PyYAML: the layout differs, the
YAML documents are the same (rosbag2, rosbags and mcap-ros2-support parse them).
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable

import yaml

PROFILE = "ros2"
ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
INFINITE_NS = 9_223_372_036_854_775_807   # RMW_DURATION_INFINITE
# libyaml's parser and emitter when PyYAML has them (its wheels do): a bag has a YAML
# value per channel.
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def _policy_name(value) -> str:
    name = getattr(value, "name", None)
    return str(value).lower() if name is None else name.lower()


def _duration_dict(value) -> dict:
    """``{sec, nsec}`` of an rclpy Duration (or ns); infinite (or negative) is RMW's infinite."""
    if isinstance(value, dict):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    ns = int(getattr(value, "nanoseconds", value))
    if ns < 0 or ns > INFINITE_NS:
        ns = INFINITE_NS
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_dict(profile) -> dict:
    """One offered QoS profile as rosbag2 (metadata version 9) serializes it.

    Accepts an rclpy ``QoSProfile`` (as in ``TopicEndpointInfo.qos_profile``)
    or an already serialized dict. Policies are lower-case names
    (``keep_last``, ``reliable``, ``unknown`` ...); durations ``{sec, nsec}``
    with RMW_DURATION_INFINITE = 9223372036 s 854775807 ns.
    """
    if isinstance(profile, dict):
        return dict(profile)
    return {
        "history": _policy_name(profile.history),
        "depth": int(profile.depth),
        "reliability": _policy_name(profile.reliability),
        "durability": _policy_name(profile.durability),
        "deadline": _duration_dict(profile.deadline),
        "lifespan": _duration_dict(profile.lifespan),
        "liveliness": _policy_name(profile.liveliness),
        "liveliness_lease_duration": _duration_dict(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def to_yaml(value) -> str:
    """Block YAML, keys in the order given."""
    return yaml.dump(value, Dumper=_DUMPER, default_flow_style=False, sort_keys=False,
                     allow_unicode=True)


def qos_profiles_yaml(profiles: Iterable[dict]) -> str:
    """The ``offered_qos_profiles`` channel metadata value ("" when none is known)."""
    profiles = list(profiles)
    return to_yaml(profiles) if profiles else ""


def parse_qos_profiles(text: str) -> list[dict]:
    """The profiles of an ``offered_qos_profiles`` value; [] if it is empty or not YAML."""
    if not text:
        return []
    try:
        value = yaml.load(text, Loader=_LOADER)
    except yaml.YAMLError:
        return []
    return [p for p in value if isinstance(p, dict)] if isinstance(value, list) else []


def parse_ros_distro(serialized_metadata: str) -> str:
    """``ros_distro`` of a ``serialized_metadata`` value; "" if absent or not YAML."""
    try:
        value = yaml.load(serialized_metadata, Loader=_LOADER)
    except yaml.YAMLError:
        return ""
    return str(value.get("ros_distro") or "") if isinstance(value, dict) else ""


def file_info(name: str, message_count: int, start_ns: int, end_ns: int) -> dict:
    """One entry of BagMetadata's ``files``: a file's name, start, duration and count."""
    return {"path": name, "starting_time": {"nanoseconds_since_epoch":
                                            start_ns if message_count else 0},
            "duration": {"nanoseconds": max(0, end_ns - start_ns) if message_count else 0},
            "message_count": message_count}


def bag_metadata(files: list[dict], topics: list[dict], message_count: int, start_ns: int,
                 end_ns: int, custom_data: dict[str, str]) -> dict:
    """rosbag2 ``BagMetadata`` (version 9) of a bag of ``files`` (:func:`file_info` each,
    in order).

    ``topics``: ``{name, type, serialization_format, offered_qos_profiles,
    type_description_hash, message_count}`` per topic, in channel order.
    """
    whole = file_info("", message_count, start_ns, end_ns)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": whole["duration"],
        "starting_time": whole["starting_time"],
        "message_count": message_count,
        "topics_with_message_count": [
            {"topic_metadata": {k: v for k, v in t.items() if k != "message_count"},
             "message_count": t["message_count"]} for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f["path"] for f in files],
        "files": files,
        "custom_data": custom_data or None,
        "ros_distro": ROS_DISTRO,
    }


def write_metadata_yaml(path: Path, metadata: dict) -> None:
    """``metadata.yaml`` of a rosbag2 directory (atomically replaced; no partial file left
    when the disk is full)."""
    tmp = path.with_suffix(".yaml.tmp")
    try:
        tmp.write_text(to_yaml({"rosbag2_bagfile_information": metadata}))
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
