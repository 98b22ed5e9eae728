"""Input bounds: every size a scenario file, a scenario or a command line may have (README "Bad input and limits").

One module, so that ``check``, ``simulate``, ``run`` and the nodes refuse the same inputs, and what a node would
refuse later (a relative position beyond the wire bound, a period below its 1 ns clock resolution, an array that
does not fit in memory) is refused when the scenario is read, before any process starts. Each bound is far above
what a real fleet needs; a value beyond one is a typo or an attack, not a scenario.
"""

from __future__ import annotations

# ---- the file and its YAML ------------------------------------------------------------------------------------
MAX_FILE_BYTES = 16 * 2**20
"""A scenario file (bytes): a 10,000-robot scenario is about 2.5 MB."""
MAX_YAML_DEPTH = 32
"""Nesting of YAML lists and mappings (a scenario needs 5)."""
MAX_YAML_NODES = 2_000_000
"""YAML values after expanding aliases (``*anchor``), so that an alias bomb ("billion laughs") is refused."""

# ---- text ----------------------------------------------------------------------------------------------------
MAX_NAME_CHARS = 64
"""``name`` and robot type names: 1..64 characters of ``[A-Za-z0-9_-]`` (they become file and frame names)."""
MAX_TEXT_CHARS = 10_000
"""``description``."""
MAX_EXPRESSION_CHARS = 200
"""A number written as a formula (``3*pi/4``): a short formula, not a program."""
MAX_EXPRESSION_NODES = 64
"""Syntax-tree nodes of a formula: bounds its evaluation's depth and time."""

# ---- numbers -------------------------------------------------------------------------------------------------
MAX_ROBOT_ID = 65_535
"""Robot ids are 1..65535 (a node allocates a lookup table of max id + 1 entries)."""
MAX_SEED = 2**63 - 1
"""``seed``: a non-negative 64-bit integer."""
MIN_DT_S = 1e-6
"""``dt``: the nodes stamp samples in integer nanoseconds (and refuse a period below 1 ns); 1 µs keeps the
rounding of dt to nanoseconds below 0.05 %."""
MAX_RELATIVE_M = 1.0e4
"""The wire's plausibility bound on a relative position or an edge error (m): a robot node rejects a cloud or an
event beyond it. The scene (every start, scripted path and target slot) must fit in half of it, so no relative
position or edge error of a run can exceed it."""
MAX_SPEED_M_S = 1.0e3
"""The simulator's plausibility bound on a command (m/s) when the scenario sets no ``u_max``: a command beyond it is
rejected as too large. A scenario whose first command would exceed it is refused (``scenario.bounds``)."""

# ---- sizes ---------------------------------------------------------------------------------------------------
MAX_ROBOTS = 10_000
"""Robots in one scenario."""
MAX_EDGES = 100_000
"""Edges (and virtual links) in one scenario."""
MAX_SCHEDULE_STEPS = 1_000
"""``formation.schedule`` steps."""
MAX_SAMPLES = 10_000_000
"""Samples N = T/dt of one run (27.8 h at dt = 0.01 s)."""
MAX_RUN_BYTES = 2 * 2**30
"""What a run records (bytes, estimated by ``amphi_formation.scenario.bounds.run_bytes``): the events of every
sample, and the trajectory, the commands and the per-sample metrics of a run that keeps them."""
KEEP_TRAJECTORY_BYTES = 1 << 29
"""A batch run whose positions, commands and headings would take more (512 MB) streams its state metrics instead of
keeping them (10,000 robots × 6000 samples would keep 3.4 GB); a ROS run (the sim node) always keeps them."""

# ---- commands ------------------------------------------------------------------------------------------------
MAX_SWEEP_POINTS = 10_000
"""Grid points of one ``simulate --sweep``."""
MAX_JOBS = 64
"""``simulate --jobs``: worker processes."""
MAX_RUN_PROCESSES = 64
"""Processes ``amphi run`` starts for robots (a robot process costs ~100 MB; use ``--robots-per-process``)."""
MAX_RUN_ROBOTS = 1_024
"""Robot nodes in one ``amphi run``."""
MAX_REALTIME_FACTOR = 1_000.0
"""``--realtime-factor``: sim seconds per wall second, in (0, 1000]."""
MAX_PATH_CHARS = 4_096
"""An output path given on the command line (Linux PATH_MAX)."""
MAX_PATH_COMPONENT_CHARS = 255
"""One component of an output path (Linux NAME_MAX, in bytes)."""
