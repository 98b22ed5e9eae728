"""The ROS domain and Fast DDS side of a run: the domain id, the participant profile, the processes' environment.

Domain id: ``--domain-id`` if given, else the first free one of 1..232 (the range whose Fast DDS ports fit in
16 bits) starting at a point derived from this process's PID and the clock; "free" means nobody on this host has
bound the domain's first participant port (7410 + 250 d). Two orchestrators starting in the same instant could
still pick the same domain: pass ``--domain-id`` when that matters (tests do).

Network: every child (and the orchestrator's own node) gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless
``--discovery-range`` says otherwise explicitly.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from amphi_cli.common import CliError
from amphi_cli.ros_network import DISCOVERY_RANGES as DISCOVERY_RANGES  # re-exported: parsers use the light module
from amphi_cli.ros_network import DOMAIN_MAX, DOMAIN_MIN

FASTDDS_PORT_BASE, FASTDDS_DOMAIN_GAIN, FASTDDS_METATRAFFIC_UNICAST = 7400, 250, 10
OWN_ENVIRONMENT = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_LOG_DIR")
"""What the orchestrator's own participant takes over from its children's environment."""

# Fast DDS 2.14 participant profile: more and denser initial announcements and a shorter announcement period, so a
# participant that missed its peers' first announcements (processes start up to seconds apart on a loaded 2-core
# machine) is found within ~1 s instead of waiting for the default 3 s lease announcement. leaseDuration stays
# generous: a participant starved of CPU for a few seconds must not be declared dead mid-run.
# Data writers: a reliable writer's heartbeat every 100 ms instead of Fast DDS's 3 s. A reader that missed a message
# (its shared-memory port full while it was starved of CPU, or a UDP loss) asks for it again only at a heartbeat,
# and by then a lockstep sim running at 10x has written 3 s x 10 = 30 s of samples, past every keep-last history: a
# recorder frozen three times for 80 samples lost poses, clouds and commands from histories 100 deep in 3 of 6 runs
# (test_recorder.py, falling behind; docs/recording.md). Fast DDS sends periodic heartbeats only while a reader has
# not acknowledged, so a run that keeps up pays nothing for it.
FASTDDS_PROFILE_XML = """\
<?xml version="1.0" encoding="UTF-8"?>
<!-- written by amphi run: default participant profile of every process of this run -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="amphi_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>1</sec><nanosec>0</nanosec></leaseAnnouncement>
          <leaseDuration><sec>10</sec><nanosec>0</nanosec></leaseDuration>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="amphi_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


# Image sensing (docs/ros_protocol.md "Images"): the sim sends a frame as a burst of 300-900 kB images. Fast DDS's
# default shared-memory segment (512 kB per participant) holds one of them at a time; the rest fall back to UDP
# fragments, whose losses are repaired at the reliable writer's heartbeat (seconds: measured p90 0.34 s, max 3 s
# for a burst of 8 mono8 images). With a 32 MB segment the same burst takes 16 ms p50, 55 ms max. The segment is
# /dev/shm memory, allocated as it is touched; UDP stays for discovery and other hosts.
LARGE_DATA_TRANSPORTS_XML = """\
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>amphi_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>amphi_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
"""
LARGE_DATA_RTPS_XML = """\
      <userTransports>
        <transport_id>amphi_shm</transport_id>
        <transport_id>amphi_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
"""


# A frozen process and shared memory (docs/reliability.md "A frozen robot and shared memory"): Fast DDS guards each
# shared-memory listening port with an interprocess mutex, and a process stopped while one of its threads holds a
# port's mutex (the port's listener between wake-up and the next wait, or a writer inside its push) blocks every
# writer to that port until it runs again: a SIGSTOPped robot then froze the realtime sim's clock
# (`scripts/repro_frozen_listener.sh`), and a robot node frozen beside its thruster layer held a stop from the same
# host for 3-4 s (`scripts/bench/bench_thrusters.py frozen`). A participant that announces only UDP locators for user
# data has no shared-memory listening port (discovery is UDP already under LOCALHOST). It costs lockstep ~4 % (8.57x
# against 8.96x, results/bench_ab_loopback_udp.json), where a frozen robot stops the clock by design, so only
# realtime runs and the thruster layer take it; in a realtime image run the perception nodes, which read the images,
# keep their shared-memory port.
UDP_USER_DATA_XML = """\
      <defaultUnicastLocatorList>
        <locator><udpv4>{address}</udpv4></locator>
      </defaultUnicastLocatorList>
"""
LOOPBACK = "127.0.0.1"
EVERY_INTERFACE = ""  # a UDP locator without an address: Fast DDS announces every local interface's address


def fastdds_profile(large_data: bool = False, udp_user_data: str | None = None) -> str:
    """The participant profile of a run's processes: FASTDDS_PROFILE_XML, with a 32 MB shared-memory transport
    when the process sends camera images (``large_data``), and with ``udp_user_data`` user data over UDP only, so no
    shared-memory listening port: on 127.0.0.1 (``LOOPBACK``, every participant on this host) or on every interface
    (``EVERY_INTERFACE``). Both together: a sender of images that receives nothing over shared memory."""
    xml = FASTDDS_PROFILE_XML
    if large_data:
        xml = xml.replace('<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">\n',
                          '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">\n'
                          + LARGE_DATA_TRANSPORTS_XML)
        xml = xml.replace("    <rtps>\n", "    <rtps>\n" + LARGE_DATA_RTPS_XML)
    if udp_user_data is not None:
        address = f"<address>{udp_user_data}</address>" if udp_user_data else ""
        xml = xml.replace("    <rtps>\n", "    <rtps>\n" + UDP_USER_DATA_XML.format(address=address))
    return xml


def udp_user_data(mode: str) -> bool:
    """Whether a node of a run in ``mode`` takes its user data over UDP only (no shared-memory port a frozen process
    could hold): in realtime, but for the readers of images (the perception nodes); a lockstep run's clock stops with
    any frozen robot anyway, and shared memory is faster there."""
    return mode == "realtime"


def udp_user_data_address(discovery_range: str, env: Mapping[str, str]) -> str:
    """Where a participant that takes user data over UDP only listens: 127.0.0.1 when every participant it can reach
    is on this host (``one_host``), else every interface (other machines send to it)."""
    return LOOPBACK if one_host(discovery_range, env) else EVERY_INTERFACE


def one_host(discovery_range: str, env: Mapping[str, str]) -> bool:
    """Whether every participant a run can reach is on this host: ``LOCALHOST`` discovery and no
    ``ROS_STATIC_PEERS`` (with peers, other machines join over the network)."""
    return discovery_range == "LOCALHOST" and not env.get("ROS_STATIC_PEERS", "").strip()


def domain_in_use(domain_id: int) -> bool:
    """Whether a DDS participant on this host already bound the domain's first participant port."""
    port = FASTDDS_PORT_BASE + FASTDDS_DOMAIN_GAIN * domain_id + FASTDDS_METATRAFFIC_UNICAST
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return True
    return False


def pick_domain_id(in_use: Callable[[int], bool] = domain_in_use, start: int | None = None) -> int:
    """A free domain id in 1..232, searched from a PID/clock-derived start (see the module docstring)."""
    span = DOMAIN_MAX - DOMAIN_MIN + 1
    if start is None:
        start = (os.getpid() * 7919 + time.time_ns() // 1_000_000) % span
    for k in range(span):
        d = DOMAIN_MIN + (start + k) % span
        if not in_use(d):
            return d
    raise CliError("no free ROS domain id in 1..232 on this host: pass --domain-id")


def ros_environment(base: Mapping[str, str], domain_id: int, discovery_range: str,
                    profile_file: Path | None, log_dir: Path | None) -> dict[str, str]:
    """``base`` plus what every process of the run needs (domain, discovery range, DDS profile, log dir)."""
    env = dict(base)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range
    if profile_file is not None:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile_file)
    if log_dir is not None:
        env["ROS_LOG_DIR"] = str(log_dir)
    env["PYTHONUNBUFFERED"] = "1"  # logs/<node>.log up to date when a child dies
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


def apply_own_environment(env: Mapping[str, str]) -> None:
    """The orchestrator's own rclpy participant follows the same rules as its children (``env``: theirs)."""
    for key in OWN_ENVIRONMENT:
        if key in env:
            os.environ[key] = env[key]
