"""How large the command changes are that event-driven actuation sends (issue 18's commands row): per robot, the
batch engine's per-sample commands, the samples where a command changed, and |Δu| (m/s) at those changes.

    python scripts/command_changes.py                          # config/paper_tuned.yaml
    python scripts/command_changes.py config/fleet_v12.yaml --below 0.001,0.01

Why: a robot re-drives its thrusters at every change, and near d0 the APF term changes the command at every sample
by little. The "below" columns count the changes smaller than each size, the ones a send-on-delta rule (re-drive
only when the command moved more than that) would hold back. That rule is ``actuation.deadband`` (docs/design.md
§21.1; sized by scripts/study_deadband.py): ``--set actuation.deadband=0.05`` shows what is left with it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from amphi_cli.common import load  # noqa: E402
from amphi_sim.engine import run_batch  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", nargs="?", default=str(REPO / "config" / "paper_tuned.yaml"))
    ap.add_argument("--below", default="0.001,0.01", help="comma-separated |Δu| sizes, m/s")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario key")
    args = ap.parse_args(argv)
    sizes = [float(x) for x in args.below.split(",") if x.strip()]
    sc = load(args.scenario, args.set)
    result = run_batch(sc, trajectory=True)
    assert result.commands is not None
    ids = [sc.ids[i] for i in sc.controlled]
    header = ["robot", "U_i", "changes", "messages", "|du| p10", "p50", "p90"] + [f"< {s:g} m/s" for s in sizes]
    rows = []
    updates = {r.robot: r.updates for r in result.summary.robots}
    for b, rid in enumerate(ids):
        du = np.linalg.norm(np.diff(result.commands[:, b], axis=0), axis=1)
        du = du[du > 0]
        q = np.quantile(du, [0.1, 0.5, 0.9]) if du.size else np.full(3, np.nan)
        rows.append([str(rid), str(updates.get(rid, "-")), str(int(result.command_changes[b])),
                     str(int(result.command_messages[b])), *(f"{v:.4f}" for v in q),
                     *(str(int((du < s).sum())) for s in sizes)])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print(f"{sc.name}: {sc.samples} samples; command changes counted on the world-frame commands (turn rates aside)")
    print("  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True)))
    for r in rows:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))
    print(f"\nreproduce: python scripts/command_changes.py {' '.join(sys.argv[1:])}".rstrip())
    return 0


if __name__ == "__main__":
    sys.exit(main())
