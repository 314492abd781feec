"""The docs' history figure (docs/guide/check.md): a simulated fleet of three rigs checked weekly.

Each rig (configs/sim.yaml's plant; rig-2's bar 2 cm longer) is identified once as its
baseline (`rig identify FILE --rig NAME --history DB --out NAME.yaml`), then checked every
week for ten weeks (`rig check FILE --baseline NAME.yaml --recorded DATE --history DB`)
on recordings like `rig record --sim --duration 10` makes, each with its own noise. rig-3's
bearing wears: its Coulomb friction grows by 3% a week. Then `rig history --history DB --plots
DIR` draws every parameter; the Coulomb friction plot is copied to
docs/figures/history-coulomb.png and the table and fleet line are printed.

    python benchmarks/history_figure.py [--out docs/figures]
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig import plant  # noqa: E402
from rig.synthetic import hidden_effect_record, record_to_csv  # noqa: E402

TRUE = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.06151, coulomb_rad_s2=0.04273)
RIGS = {
    "rig-1": TRUE,
    "rig-2": dataclasses.replace(TRUE, stiffness_per_s2=plant.stiffness_from_length(0.52)),
    "rig-3": TRUE,
}
WEAR_PER_WEEK = {"rig-3": 0.03}
WEEKS = 10


def rig_cli(*argv: str) -> str:
    done = subprocess.run([sys.executable, "-m", "rig.cli", *argv], cwd=ROOT, capture_output=True, text=True)
    if done.returncode not in (0, 3, 4):
        sys.exit(f"rig {' '.join(argv)} failed ({done.returncode}): {done.stderr}")
    return done.stdout


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "figures"), help="where the figure goes")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        db = folder / "history.sqlite"
        seed = 0
        for name, params in RIGS.items():
            seed += 1
            base = folder / f"{name}-baseline.csv"
            record_to_csv(hidden_effect_record(params, duration_s=10, theta0_rad=1.0, noise_rad=2e-4, rest_s=0.5, seed=seed), base)
            rig_cli(
                "identify", str(base), "--rig", name, "--history", str(db), "--recorded", "2026-01-01T09:00:00",
                "--out", str(folder / f"{name}.yaml"),
            )
            for week in range(1, WEEKS + 1):
                seed += 1
                worn = dataclasses.replace(params, coulomb_rad_s2=params.coulomb_rad_s2 * (1 + WEAR_PER_WEEK.get(name, 0.0) * week))
                path = folder / f"{name}-week{week:02d}.csv"
                record_to_csv(hidden_effect_record(worn, duration_s=10, theta0_rad=1.0, noise_rad=2e-4, rest_s=0.5, seed=seed), path)
                day = f"2026-{1 + (7 * week) // 31:02d}-{1 + (7 * week) % 31:02d}T09:00:00"
                out = rig_cli("check", str(path), "--baseline", str(folder / f"{name}.yaml"), "--history", str(db), "--recorded", day)
                print(f"{name} week {week}: " + next(line for line in out.splitlines() if "verdict:" in line).strip())
        plots = folder / "plots"
        print(rig_cli("history", "--history", str(db), "--plots", str(plots)))
        target = Path(args.out)
        target.mkdir(parents=True, exist_ok=True)
        shutil.copy(plots / "coulomb-coulomb.png", target / "history-coulomb.png")
        print(f"figure: {target / 'history-coulomb.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
