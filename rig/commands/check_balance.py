"""`rig check BALANCE.mcap --baseline R`: a balance run's online estimates as a drift signal.

`rig check` hands a balance log (an MCAP file with a ``balance`` summary, `rig balance
--out`) here: its drive constant and friction, estimated while the loop ran
(`rig.control.drift`), are compared with the baseline results file, and the verdict is
printed as for a free vibration: ok (exit 0) or drifted (exit 3), ``--json`` one object.
A balance run is not a history session (the history holds free-vibration fits); the
options for a recording made now (--sim, --port, --duration, --out) do not apply.

Failure modes: `DataError` (exit 2) for a balance log without estimates; the baseline's
`ConfigError`s.
"""

from __future__ import annotations

import json

from rig.jsonable import json_safe


def is_balance_run(path) -> bool:
    from rig.control.drift import is_balance_log

    return is_balance_log(path)


def run(args) -> int:
    from rig.control.drift import check_balance_log

    drift = check_balance_log(args.file, args.baseline)
    if args.json:
        print(json.dumps(json_safe(drift.to_json()), indent=2))
    else:
        print("\n".join(drift.lines()))
    return drift.exit_code
