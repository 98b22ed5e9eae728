"""``amphi simulate --sweep --dask``: a local dask.distributed cluster of 2 workers gives the table of one process;
tasks carry the scenario's text, so a worker on another machine needs no copy of the file."""

from __future__ import annotations

import argparse
import json
import shutil
import socket
from pathlib import Path

import pytest

from amphi_cli import parallel
from amphi_cli.main import main
from amphi_cli.parallel import parse_dask
from amphi_cli.simulate import parse_sweep, sweep_point, sweep_tasks
from conftest import CONFIG

pytest.importorskip("distributed", reason="the dask extra is not installed (pip install 'amphi[dask]')")

SWEEP = [str(CONFIG / "paper_fig8.yaml"), "--set", "duration=2", "--sweep", "trigger.sigma=0.2:0.5:2",
         "--sweep", "seed=0:1:2"]  # an integer key as well


@pytest.mark.timeout(240)
def test_dask_sweep_equals_one_process(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    tables = {}
    for where in (["--jobs", "1"], ["--dask", "local:2"]):
        out = tmp_path / f"{where[1]}.json"
        assert main(["simulate", *SWEEP, *where, "--json", str(out)]) == 0
        captured = capsys.readouterr()
        assert "4/4 runs" in captured.err  # the progress bar reached the end
        tables[where[0]] = (captured.out, json.loads(out.read_text()))
    assert tables["--dask"] == tables["--jobs"]
    assert "4 runs on dask local:2" in captured.err


def test_dask_address_errors_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", *SWEEP, "--dask", "local:0"]) == 2
    assert "local:N" in capsys.readouterr().err
    # argparse: --jobs and --dask exclude each other (the guarded entry: one line, exit 2)
    assert main(["simulate", *SWEEP, "--dask", "local:2", "--jobs", "2"]) == 2
    assert "not allowed with argument" in capsys.readouterr().err
    assert main(["simulate", *SWEEP, "--dask", "local:100000"]) == 2  # no more workers than --jobs allows
    assert "1..64 workers" in capsys.readouterr().err


def test_a_task_carries_the_scenario_text(tmp_path: Path) -> None:
    copy = tmp_path / "paper_fig8.yaml"
    shutil.copy(CONFIG / "paper_fig8.yaml", copy)
    args = argparse.Namespace(scenario=str(copy), set=["duration=1"], allow_gamma_above_bound=False)
    tasks = sweep_tasks(args, parse_sweep(["trigger.sigma=0.3:0.3:1"]))
    copy.unlink()  # as on a worker that has no copy of the file
    index, row = sweep_point(tasks[0])
    assert index == 0 and isinstance(row, dict) and row["trigger.sigma"] == 0.3 and row["events"] > 0


# (any host here is 127.0.0.1: were one accepted by mistake, the test would connect to nothing else)
@pytest.mark.parametrize("address", ["127.0.0.1", "foo", "tcp://", "tcp://127.0.0.1", "127.0.0.1:", "127.0.0.1:0",
                                     "127.0.0.1:99999", "127.0.0.1:8786/x", "user@127.0.0.1:8786",
                                     "tls://127.0.0.1:8786", " "])
def test_a_scheduler_address_without_a_port_is_bad_input(address: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", *SWEEP, "--dask", address]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("amphi: error: --dask "), err  # before any bar or connection
    assert "tcp://HOST:PORT" in err and "HOST:PORT" in err and "local:N" in err


def test_scheduler_address_forms() -> None:
    assert parse_dask("tcp://127.0.0.1:8786") == ("tcp://127.0.0.1:8786", 0)
    assert parse_dask("127.0.0.1:8786") == ("tcp://127.0.0.1:8786", 0)
    assert parse_dask("sched-1.lab:8786") == ("tcp://sched-1.lab:8786", 0)
    assert parse_dask("[::1]:8786") == ("tcp://[::1]:8786", 0)
    assert parse_dask("local:2") == ("local", 2)


@pytest.mark.timeout(60)
def test_connecting_says_so_before_waiting(capsys: pytest.CaptureFixture[str],
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    with socket.socket() as s:  # a port on 127.0.0.1 that nothing listens on (bound, then released)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(parallel, "DASK_CONNECT_TIMEOUT_S", 1.0)
    assert main(["simulate", *SWEEP, "--dask", f"127.0.0.1:{port}"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == f"amphi simulate: connecting to the Dask scheduler at tcp://127.0.0.1:{port} (timeout 1 s)…"
    assert lines[-1].startswith(f"amphi: error: --dask 127.0.0.1:{port}: cannot reach the scheduler")
    assert not any("runs," in line for line in lines)  # no progress bar before the scheduler answered
