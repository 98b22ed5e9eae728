"""Scenario YAML (docs/design.md): schema, loader and validation.

Every problem is reported as a ``ScenarioError`` naming the field (a path such as ``robots[2].position``) and the
reason, so the CLI can print one line and exit 2. ``schema`` holds the validated ``Scenario`` and what is derived from
it, ``sections`` the parsers of its parts, ``checks`` the whole-scenario checks, ``load`` the reader.
"""

from amphi_formation.fields import ScenarioError, number
from amphi_formation.scenario.bounds import check_bounds, check_recording, keeps_trajectory, run_bytes
from amphi_formation.scenario.checks import CONSISTENCY_TOLERANCE, gamma_warning, require_gamma_ok
from amphi_formation.scenario.load import (
    TOP_KEYS,
    apply_override,
    from_dict,
    key_path,
    load_scenario,
    parse_scenario,
    with_overrides,
)
from amphi_formation.scenario.reader import load_yaml, read_text
from amphi_formation.scenario.schema import (
    SCHEDULE_EPS,
    EdgeSpec,
    LinkSpec,
    Reshape,
    ReshapeStep,
    RobotSpec,
    Scenario,
)
from amphi_formation.scenario.sightlines import sightline_warnings

__all__ = [
    "CONSISTENCY_TOLERANCE",
    "SCHEDULE_EPS",
    "TOP_KEYS",
    "EdgeSpec",
    "LinkSpec",
    "Reshape",
    "ReshapeStep",
    "RobotSpec",
    "Scenario",
    "ScenarioError",
    "apply_override",
    "check_bounds",
    "check_recording",
    "from_dict",
    "gamma_warning",
    "keeps_trajectory",
    "key_path",
    "load_scenario",
    "load_yaml",
    "number",
    "parse_scenario",
    "read_text",
    "require_gamma_ok",
    "run_bytes",
    "sightline_warnings",
    "with_overrides",
]
