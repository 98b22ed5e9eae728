"""The orchestrator behind ``amphi run`` (docs/ros_protocol.md): one sim process + one robot process per controlled
robot, supervised from here.

Steps: validate the scenario; write the run directory; pick a ROS domain; spawn the children with the venv's python
and the full environment (docs/design.md §14), each with its own log; wait until every node reports ``state=ready`` on
``/diagnostics``; publish the latched ``/formation/start``; show progress from the sim's diagnostics; when the sim
exits 0, stop the robots and read ``<run_dir>/summary.json``.

Run directory (default ``runs/<scenario>-<YYYYmmdd-HHMMSS>/``)::

    scenario.yaml          the resolved scenario (overrides applied) every node loads
    params/sim.yaml        ROS ``ros__parameters`` of each node (amphi_ros.params.write_params)
    params/robot<i>.yaml
    params/recorder.yaml   with --record
    fastdds_profile.xml    Fast DDS participant profile (FASTRTPS_DEFAULT_PROFILES_FILE of every process)
    fastdds_profile_images.xml   the perception nodes' own in a realtime image run (they read the images)
    logs/<node>.log        stdout + stderr of each child; logs/ros/ holds the ROS log files (ROS_LOG_DIR)
    logs/orchestrator_shm.json, logs/shm_cleanup.json   the Fast DDS /dev/shm objects seen and removed
    pids.json              {"orchestrator": pid, "children": {"sim": pid, "robot1": pid, ...}}
    roster.json            each node's DDS participant, checked against its child's pid (.pins)
    summary.json, positions.npy, events.npy   written by the sim at the end

Domain id and network (LOCALHOST discovery unless ``--discovery-range`` says otherwise): :mod:`.dds`. Stopping:
Ctrl-C/SIGTERM stop every child (SIGINT, after 2 s SIGTERM, after 2 more s SIGKILL), then the exit status is
130/143; Fast DDS /dev/shm files a SIGKILLed child left behind are removed (:mod:`.supervisor`, :mod:`.shm`).

One concern per module: :mod:`.plan` (options, validation, the run directory, the children), :mod:`.dds` (domain
id, Fast DDS profile, environment), :mod:`.shm` (/dev/shm forensics), :mod:`.pins` (the children's participants),
:mod:`.supervisor` (the child processes),
:mod:`.monitor` (the orchestrator's own ROS node), :mod:`.progress` (stderr), :mod:`.session` (``run``: the main
loop from start to cleanup). The names below are re-exported for ``from amphi_cli import orchestrator``.
"""

from amphi_cli.common import CliError, process_running
from amphi_cli.orchestrator.dds import (
    DISCOVERY_RANGES,
    DOMAIN_MAX,
    DOMAIN_MIN,
    FASTDDS_PROFILE_XML,
    domain_in_use,
    pick_domain_id,
    ros_environment,
)
from amphi_cli.orchestrator.monitor import RosMonitor
from amphi_cli.orchestrator.plan import (
    SIM_CHILD,
    ChildSpec,
    RunOptions,
    RunPlan,
    default_run_dir,
    prepare,
    resolve_scenario,
    robot_children,
    write_scenario,
)
from amphi_cli.orchestrator.progress import Progress
from amphi_cli.orchestrator.session import (
    EXIT_FAILED,
    EXIT_INTRUDER,
    EXIT_OK,
    RunError,
    RunOutcome,
    read_summary,
    run,
)
from amphi_cli.orchestrator.shm import (
    SHM_DIR,
    dds_receive_threads,
    remove_stale_shm,
    shm_base,
    shm_files_of,
    shm_listening_ports,
    shm_lock_holders,
    shm_owned_by,
    stale_shm,
)
from amphi_cli.orchestrator.supervisor import (
    Child,
    Supervisor,
    describe_status,
    kill_children,
    log_tail,
    read_child_pids,
)

__all__ = [
    "DISCOVERY_RANGES",
    "DOMAIN_MAX",
    "DOMAIN_MIN",
    "EXIT_FAILED",
    "EXIT_INTRUDER",
    "EXIT_OK",
    "FASTDDS_PROFILE_XML",
    "SHM_DIR",
    "SIM_CHILD",
    "Child",
    "ChildSpec",
    "CliError",
    "Progress",
    "RosMonitor",
    "RunError",
    "RunOptions",
    "RunOutcome",
    "RunPlan",
    "Supervisor",
    "dds_receive_threads",
    "default_run_dir",
    "describe_status",
    "domain_in_use",
    "kill_children",
    "log_tail",
    "pick_domain_id",
    "prepare",
    "process_running",
    "read_child_pids",
    "read_summary",
    "remove_stale_shm",
    "resolve_scenario",
    "robot_children",
    "ros_environment",
    "run",
    "shm_base",
    "shm_files_of",
    "shm_listening_ports",
    "shm_lock_holders",
    "shm_owned_by",
    "stale_shm",
    "write_scenario",
]
