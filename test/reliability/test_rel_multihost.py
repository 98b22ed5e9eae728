"""Fault 6 (multi-host): the sim and each robot node on its own "computer" — a network namespace of its own, joined
to the others by a veth link into a bridge namespace — running paper_fig8 end to end in lockstep, equal to the
batch engine; and in realtime with `amphi sim` and `amphi robot` started by hand, as on real robots, whose user data
then goes over UDP on every interface (docs/reliability.md "A frozen robot and shared memory").

The namespaces are created here (``ip netns add``, as root) and deleted in ``finally``; they have no link to the
host's namespace, so traffic can only flow between them. Discovery is configured explicitly: no multicast
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and the other computers' addresses as static peers
(``ROS_STATIC_PEERS``). The namespaces share /dev/shm, but Fast DDS uses shared memory only towards participants with
its own host id (a hash of the IPv4 addresses it sees), which differ here, so every message crosses a veth link,
which the link counters confirm.

Loss across the links with ``tc netem`` would be the next step; this kernel has no ``sch_netem`` (``tc qdisc add
... netem`` answers "Specified qdisc kind is unknown"), so that test skips with the reason.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rel_harness import CONFIG, NodeRun, dds_receive_threads, free_domain, ros_env, scenario_file, stop_procs, wait_for

from amphi_formation.scenario import load_scenario
from amphi_sim.engine import run_batch

SUBNET = "10.213.7"  # addresses exist only inside the namespaces created here


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=20)


def netns_unavailable() -> str | None:
    """Why network namespaces cannot be used here, or None."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return "not root: `ip netns add` needs CAP_SYS_ADMIN"
    name = f"amphiprobe{os.getpid()}"
    probe = _ip("netns", "add", name, check=False)
    if probe.returncode != 0:
        return f"`ip netns add` failed: {probe.stderr.strip()}"
    _ip("netns", "del", name, check=False)
    return None


@contextmanager
def lan(hosts: list[str]) -> Iterator[dict[str, tuple[str, str, str]]]:
    """Namespaces ``<p>-<host>`` with ``SUBNET.<i+1>/24`` on a veth into the bridge namespace ``<p>-br``.

    Yields host -> (namespace, address, veth name). Everything is deleted on exit."""
    p = f"am{os.getpid() % 100000}"
    bridge = f"{p}-br"
    made: list[str] = []
    try:
        _ip("netns", "add", bridge)
        made.append(bridge)
        _ip("-n", bridge, "link", "add", "br0", "type", "bridge")
        _ip("-n", bridge, "link", "set", "br0", "up")
        out = {}
        for i, host in enumerate(hosts):
            ns, addr, dev, peer = f"{p}-{host}", f"{SUBNET}.{i + 1}", f"{p}h{i}", f"{p}b{i}"
            _ip("netns", "add", ns)
            made.append(ns)
            _ip("-n", ns, "link", "add", dev, "type", "veth", "peer", "name", peer, "netns", bridge)
            _ip("-n", bridge, "link", "set", peer, "master", "br0")
            _ip("-n", bridge, "link", "set", peer, "up")
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            out[host] = (ns, addr, dev)
        yield out
    finally:
        for ns in reversed(made):
            _ip("netns", "del", ns, check=False)


def link_bytes(ns: str, dev: str) -> int:
    """Bytes received + sent on ``dev`` in namespace ``ns``."""
    info = json.loads(_ip("-n", ns, "-s", "-j", "link", "show", dev).stdout)[0]["stats64"]
    return int(info["rx"]["bytes"]) + int(info["tx"]["bytes"])


def run_across_namespaces(tmp_path: Path, netem_loss: str | None = None) -> tuple[dict[str, Any], dict[str, int]]:
    """paper_fig8 in lockstep with the sim and each robot in a namespace of its own (``netem_loss``: e.g. "10%"
    dropped on the sim's link), asserted equal to the batch engine; returns the summary and each link's bytes."""
    scenario = CONFIG / "paper_fig8.yaml"
    sc = load_scenario(scenario)
    hosts = ["sim"] + [f"robot{sc.ids[i]}" for i in sc.controlled]
    domain = free_domain()
    with lan(hosts) as net:
        if netem_loss:
            ns, _, dev = net["sim"]
            subprocess.run(["ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", dev, "root", "netem", "loss",
                            netem_loss], check=True, capture_output=True, timeout=20)
        peers = ";".join(addr for _, addr, _ in net.values())
        env = ros_env(domain, ROS_STATIC_PEERS=peers)
        with NodeRun(scenario, tmp_path / "run", domain_id=domain, env=env,
                     prefix=lambda name: ["ip", "netns", "exec", net[name][0]]) as run:
            run.wait_sim(80)
        crossed = {h: link_bytes(ns, dev) for h, (ns, _, dev) in net.items()}
    summary = run.summary()
    batch = run_batch(sc)
    np.testing.assert_array_equal(np.load(run.run_dir / "positions.npy"), batch.positions)
    assert [e["events"] for e in summary["edges"]] == [e.events for e in batch.summary.edges]
    assert summary["extra"]["events_complete"] is True and summary["extra"]["rejected_inputs"] == {}
    return summary, crossed


@pytest.mark.timeout(90)
def test_paper_fig8_across_network_namespaces(tmp_path: Path, record_property: pytest.RecordProperty) -> None:
    reason = netns_unavailable()
    if reason:
        pytest.skip(f"network namespaces unavailable: {reason}")
    summary, crossed = run_across_namespaces(tmp_path)
    # every computer's traffic went over its veth link: clouds, commands, events, discovery
    assert all(b > 100_000 for b in crossed.values()), crossed
    record_property("veth_bytes", crossed)
    record_property("sim_per_wall", summary["extra"]["sim_per_wall"])


@pytest.mark.timeout(120)
def test_hand_started_realtime_nodes_across_network_namespaces(tmp_path: Path) -> None:
    """`amphi sim` and `amphi robot` in realtime, each on its own computer with the others as static peers: they take
    user data over UDP on every interface (no shared-memory port), and the run forms as the batch engine does."""
    reason = netns_unavailable()
    if reason:
        pytest.skip(f"network namespaces unavailable: {reason}")
    duration = 10.0
    file = scenario_file(tmp_path, "paper_fig8.yaml", {"duration": duration})
    sc = load_scenario(file)
    robots = [sc.ids[i] for i in sc.controlled]
    domain = free_domain()
    amphi = [sys.executable, "-m", "amphi_cli.main"]
    cmds = {"sim": [*amphi, "sim", "--scenario", str(file), "--mode", "realtime", "--domain-id", str(domain),
                    "--run-dir", str(tmp_path / "sim")]}
    cmds |= {f"robot{r}": [*amphi, "robot", "--scenario", str(file), "--id", str(r), "--domain-id", str(domain)]
             for r in robots}
    procs: dict[str, subprocess.Popen[bytes]] = {}

    def logs(what: str) -> str:
        return "\n".join([what, *(f"--- {n}:\n{(tmp_path / f'{n}.log').read_text(errors='replace')[-2000:]}"
                                   for n in procs)])

    with lan(list(cmds)) as net:
        env = ros_env(domain, ROS_STATIC_PEERS=";".join(addr for _, addr, _ in net.values()))
        try:
            for name, cmd in cmds.items():
                with (tmp_path / f"{name}.log").open("wb") as log:
                    procs[name] = subprocess.Popen(["ip", "netns", "exec", net[name][0], *cmd], env=env, stdout=log,
                                                   stderr=subprocess.STDOUT)
            # every node's receive threads, read while the run goes (a UDP one each: the read worked)
            threads: dict[str, list[str]] = {}

            def all_listening() -> bool:
                threads.update({n: dds_receive_threads(p.pid) for n, p in procs.items()})
                return all(any(t.startswith("dds.udp.") for t in ts) for ts in threads.values())

            wait_for(all_listening, 60, "every node's receive threads", logs)
            assert not any(t.startswith("dds.shm.") for ts in threads.values() for t in ts), threads
            wait_for(lambda: procs["sim"].poll() is not None, 90, "the sim's end", logs)
            assert procs["sim"].returncode == 0, logs(f"sim exit {procs['sim'].returncode}")
            crossed = {h: link_bytes(ns, dev) for h, (ns, _, dev) in net.items()}
        finally:
            stop_procs(list(procs.values()))
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert summary["extra"]["events_complete"] is True and summary["extra"]["rejected_inputs"] == {}, summary["extra"]
    assert all(b > 100_000 for b in crossed.values()), crossed  # each computer's traffic went over its link
    batch = run_batch(sc).summary  # realtime is not bit-identical, but forms alike
    for got, want in zip(summary["edges"], batch.edges, strict=True):
        assert abs(got["final_error_m"] - want.final_error_m) < 0.05, (got, want)


def netem_unavailable() -> str | None:
    """Why ``tc netem`` cannot be used here (None: it can), probed on a throw-away namespace link."""
    with lan(["a"]) as net:
        ns, _, dev = net["a"]
        r = subprocess.run(["ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", dev, "root", "netem", "loss",
                            "10%"], capture_output=True, text=True, timeout=20)
    return None if r.returncode == 0 else (r.stderr.strip() or f"exit {r.returncode}")


@pytest.mark.timeout(120)
def test_loss_across_the_links_with_netem(tmp_path: Path) -> None:
    """10 % of the sim's packets dropped on the wire: the reliable QoS re-sends, lockstep still equals the batch
    engine bit for bit."""
    reason = netns_unavailable()
    if reason:
        pytest.skip(f"network namespaces unavailable: {reason}")
    reason = netem_unavailable()
    if reason:
        pytest.skip(f"tc netem unavailable in this kernel: {reason} (the loss study uses the nodes' seeded "
                    "input-path loss instead: scripts/loss_study.py)")
    run_across_namespaces(tmp_path, netem_loss="10%")
