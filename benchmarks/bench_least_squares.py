"""Benchmark: rig's own Levenberg-Marquardt against `scipy.optimize.least_squares`.

The identify benchmark's record (`bench_identify.make_csv`: Coulomb friction at the
paper's values, l = 0.5 m, 10 s at 1 kHz, noise 5e-4 rad) is identified by whole
`rig identify FILE --json` processes (``--length 0.5``, and with k fitted), once per
solver and repeat, alternated:

- ``rig``: `rig.identify.fit.levenberg_marquardt`, as shipped;
- ``trf``: `least_squares(method="trf", bounds=...)`, the same bounds;
- ``lm``: `least_squares(method="lm")` (MINPACK; it takes no bounds, so the fit is
  unbounded).

Each scipy solver replaces `levenberg_marquardt` in the child process (`_SOLVER_SWITCH`),
with the same residuals, the same forward-difference Jacobian, the same tolerance (as
xtol and ftol) and the same evaluation budget, so the rest of the process (the window,
the starts, the standard errors, the plant) is the same. Prints wall and CPU medians,
each model's parameters, sigma and residual evaluations, and the largest difference of
every parameter and sigma from rig's solver, relative.

    python benchmarks/bench_least_squares.py [--repeat N]

Failure modes: a failing `rig identify` run stops the benchmark with its stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_identify import make_csv  # noqa: E402

SOLVERS = ("rig", "trf", "lm")

_SOLVER_SWITCH = """
import sys
sys.path.insert(0, {root!r})
solver = {solver!r}
if solver != "rig":
    import numpy as np
    from scipy.optimize import least_squares
    from rig.identify import fit

    def scipy_solver(residuals, jacobian, x0, lower, upper, *, max_nfev=200, tolerance=1e-8, spent=None):
        bounds = (lower, upper) if solver == "trf" else (-np.inf, np.inf)
        out = least_squares(
            residuals, x0, jac=jacobian, bounds=bounds, method=solver, x_scale="jac",
            xtol=tolerance, ftol=tolerance, gtol=1e-12, max_nfev=max_nfev,
        )
        if not np.isfinite(out.cost):
            status = fit.FitStatus.DIVERGED
        else:
            status = fit.FitStatus.CONVERGED if out.success else fit.FitStatus.BUDGET
        return fit._Solution(out.x, out.fun, out.jac, float(out.cost), int(out.nfev), status, str(out.message))

    fit.levenberg_marquardt = scipy_solver
from rig import cli
sys.exit(cli.main(sys.argv[1:]))
"""


def run(csv: Path, solver: str, *extra: str) -> tuple[float, float, dict]:
    """(wall s, CPU s, JSON) of one whole `rig identify` process with ``solver``."""
    code = _SOLVER_SWITCH.format(root=str(ROOT), solver=solver)
    command = [sys.executable, "-c", code, "identify", str(csv), "--json", *extra]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        sys.exit(f"rig identify with {solver} failed ({done.returncode}):\n{done.stderr}")
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return wall, cpu, json.loads(done.stdout)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="runs per solver and setting (medians reported)")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} at the start")
    with tempfile.TemporaryDirectory() as folder:
        csv = Path(folder) / "bench_coulomb_10s_1khz.csv"
        floor = make_csv(csv)
        print(f"record: 10 s at 1 kHz, Coulomb c1 = 0.06151, c2 = 0.04273, noise floor {floor:.4g} rad")
        run(csv, "rig", "--length", "0.5")  # warm-up: the plant's compiled module
        for setting, extra in (("--length 0.5", ("--length", "0.5")), ("k fitted", ())):
            walls = {s: [] for s in SOLVERS}
            cpus = {s: [] for s in SOLVERS}
            results = {}
            for i in range(args.repeat):
                order = SOLVERS if i % 2 == 0 else SOLVERS[::-1]
                for solver in order:
                    wall, cpu, out = run(csv, solver, *extra)
                    walls[solver].append(wall)
                    cpus[solver].append(cpu)
                    results[solver] = out
            print(f"\n{setting}:")
            for solver in SOLVERS:
                out = results[solver]
                fits = sum(m["elapsed_s"] for m in out["models"].values())
                print(
                    f"  {solver:4}: median {np.median(walls[solver]):.3f} s wall, {np.median(cpus[solver]):.3f} s CPU, "
                    f"fits {fits:.3f} s; k {out['k']:.6g}"
                )
                for name, m in out["models"].items():
                    params = ", ".join(f"{c} {v:.6g}" for c, v in m["params"].items())
                    print(f"        {name:8} {params}, sigma {m['sigma']:.6g} rad")
            reference = results["rig"]
            for solver in SOLVERS[1:]:
                worst = 0.0
                for name, m in results[solver]["models"].items():
                    ours = reference["models"][name]
                    for c, v in m["params"].items():
                        worst = max(worst, abs(v - ours["params"][c]) / max(abs(ours["params"][c]), 1e-12))
                    worst = max(worst, abs(m["sigma"] - ours["sigma"]) / ours["sigma"])
                ratio = np.median(walls[solver]) / np.median(walls["rig"])
                print(f"  {solver} vs rig: wall x{ratio:.2f}, largest relative difference of a parameter or sigma {worst:.2e}")
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
