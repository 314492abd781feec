"""`rig lqr`: design the balance controller and say whether it is stable.

Linearises the plant at upright on the cubic friction model (from ``--params``, the
identifier's results file, or the balance config's nominal plant), designs the
continuous LQR and the discrete one (zero-order hold at the loop rate, one-sample
delay as an extra state), and prints A, B, the gains, the closed-loop eigenvalues with a
plain verdict, and the delay margin; then the eigenvalues of the loop as it runs, with
its estimator in it (``--estimator`` or the config's: the filtered difference of alpha',
or the Kalman observer of `rig.control.design.design_observer`); then the pre-flight
(`rig.control.preflight`): which parameters were identified and which are defaults, and
the design run on plants off by +-20% in a and l from a catch (``--swing-up``: the
swing-up's catch) with a push, the worst track and angle. The verdict is STABLE only when both
the state-feedback design and that loop are, and REFUSED when a results file leaves a
parameter at its default whose plausible error puts the margin at risk (the line says
which and the commands that identify it). ``--json`` prints one object instead (with
``preflight``).

Failure modes: `UsageError` (exit 2) for a missing params file, a bad rate, or a params
file whose plant has Coulomb or Stribeck friction (e.g. from `rig diagnose --out`: it
cannot be linearised, and the message says to use `rig identify --out`'s file);
`ModelError` when the LQR has no solution; `ConfigError` for a bad balance config. Exit 0 when the design is
stable, 1 when it is not or the pre-flight refuses it.
"""

from __future__ import annotations

import contextlib
import json
import math

from rig.arguments import config_file_value, config_value, loaded, shown_default
from rig.configuration import Range, option
from rig.control.config import BalanceConfig
from rig.errors import ModelError, RigError, UsageError
from rig.jsonable import finite_or_none
from rig.outputs import INPUT, FileOption


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "lqr",
        help="design the LQR balance gain and check its stability",
        description=(
            "Design the balance controller: linearise eqs. (1)-(2) at upright with the cubic "
            "friction model, continuous LQR and discrete LQR (ZOH at the loop period, one-sample "
            "delay), Q and R from configs/balance.yaml. Prints A, B, K, closed-loop eigenvalues, a "
            "stable/unstable verdict and the delay margin. Exit status 1 if unstable."
        ),
    )
    shown_default(
        parser.add_argument(
            "--params", type=FileOption(INPUT, "results", "results"), metavar="FILE",
            help="identified results file from `rig identify` (default: nominal_plant in %(shown_default)s, or --balance-config's)",
        ),
        config_file_value("balance"),
    )
    shown_default(
        parser.add_argument(
            "--rate", type=option((BalanceConfig, "rate_hz")), metavar="HZ",
            help="loop rate to design for, 200 to 10000 (default: %(shown_default)s)",
        ),
        config_value("balance", loaded(BalanceConfig, "balance"), "rate_hz", "Hz"),
    )
    shown_default(
        parser.add_argument(
            "--balance-config", type=FileOption(INPUT, "config", "config:balance"), metavar="FILE",
            help="balance config YAML (default: %(shown_default)s)",
        ),
        config_file_value("balance"),
    )
    add_estimator_argument(parser)
    parser.add_argument(
        "--swing-up", action="store_true",
        help="pre-flight the swing-up's catch (at its catch angle and rate, with the online re-design) instead of a catch by hand",
    )
    shown_default(
        parser.add_argument(
            "--half-span", type=option(Range(0, 100, low_open=True, unit="m")), metavar="M",
            help="the pre-flight's safe half-span, m (default: %(shown_default)s; rig balance uses the device's own)",
        ),
        _half_span_value,
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def _half_span_value() -> str:
    """--half-span's default as --help shows it: half the simulator's travel less the rig's margin."""
    from rig.arguments import raw_loaded
    from rig.configuration import RigConfig, SimConfig

    try:  # the files' values as written: building the sim config would import NumPy into --help
        sim = raw_loaded(SimConfig, "sim")()
        margin = raw_loaded(RigConfig, "rig")().travel_margin_m
    except Exception as exc:  # noqa: BLE001 - --help shows what it can; the run reports it properly
        return f"half the simulator's travel less the rig config's travel margin (unreadable: {str(exc).splitlines()[0][:80]})"
    half = 0.5 * (sim.travel_max_m - sim.travel_min_m) - margin
    return f"{half:g} m, half the simulator's travel less the rig config's travel margin"


def add_estimator_argument(parser) -> None:
    """``--estimator filtered|kalman``, shared with `rig balance`."""
    shown_default(
        parser.add_argument(
            "--estimator",
            choices=("filtered", "kalman"),
            help="state estimate in the loop: the filtered difference or the Kalman observer (default: %(shown_default)s)",
        ),
        config_value("balance", loaded(BalanceConfig, "balance"), "estimator"),
    )


def _complex_list(values) -> list[dict]:
    import numpy as np

    return [{"re": float(np.real(v)), "im": float(np.imag(v))} for v in values]


def design_from_args(args):
    """(Design, config, params source) for the shared --params/--rate/--balance-config/--estimator."""
    from rig.control.params import design_from_files

    with numerics_checked(args.params):
        return design_from_files(args.params, args.balance_config, rate_hz=args.rate, estimator=getattr(args, "estimator", None))


@contextlib.contextmanager
def numerics_checked(params_path):
    """NumPy's and SciPy's numerical warnings (overflow, invalid values, a QZ iteration that
    failed: a plant at the edge of its range, k or a of 1e300 or 1e-300) as one
    `ModelError` naming the file, instead of lines of warnings before an error or a result."""
    import warnings

    import numpy as np

    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error", RuntimeWarning)
        warnings.filterwarnings("error", category=UserWarning, module="scipy")
        try:
            from scipy.linalg import LinAlgWarning

            warnings.simplefilter("error", LinAlgWarning)
        except ImportError:  # pragma: no cover - SciPy has had it since 1.1
            pass
        try:
            yield
        except (ArithmeticError, RuntimeWarning, UserWarning) as exc:
            if isinstance(exc, RigError):
                raise
            where = f"--params {params_path}" if params_path else "the balance config's nominal_plant"
            raise ModelError(
                f"{where}: the plant ({_plant_text(params_path)}) is beyond what the LQR design can compute "
                f"({str(exc).strip().splitlines()[0]}): are these the values identified?"
            ) from None


def _plant_text(params_path) -> str:
    """Stiffness, drive and viscous friction of the plant the design was asked for, for a message."""
    try:
        if params_path:
            from rig.results import load_results

            p = load_results(params_path).parameters()
        else:
            return "nominal_plant"
    except RigError:
        return "the file's plant"
    return f"stiffness {p.stiffness_per_s2:.3g} 1/s^2, drive {p.drive_per_s:.3g} 1/s, viscous {p.viscous_per_s:.3g} 1/s"


def _estimator_text(config) -> str:
    if config.estimator == "kalman":
        k = config.kalman
        return (
            f"the Kalman observer on x and alpha, process noise {k.angle_accel_noise_rad_s2:g} rad/s^2 and "
            f"{k.cart_accel_noise_m_s2:g} m/s^2"
        )
    return f"alpha' by a {config.velocity_filter_hz:g} Hz filtered difference"


def design_summary(design, source: str, config) -> dict:
    """The JSON form of a design (and of the loop with its estimator)."""
    import numpy as np

    from rig.control.design import loop_verdict, z_to_s

    p = design.params
    stable, loop_eig = loop_verdict(design, config)
    return {
        "params": source,
        "plant": {
            "stiffness_per_s2": p.stiffness_per_s2,
            "equivalent_length_m": p.equivalent_length_m,
            "drive_per_s": p.drive_per_s,
            "viscous_per_s": p.viscous_per_s,
            "cubic_s_rad2": p.cubic_s_rad2,
        },
        "rate_hz": design.rate_hz,
        "q": list(design.q),
        "r": design.r,
        "state": ["x", "x_dot", "alpha", "alpha_dot"],
        "A": design.A.tolist(),
        "B": design.B.ravel().tolist(),
        "K_continuous": design.K_continuous.ravel().tolist(),
        "K_discrete": design.K_discrete.ravel().tolist(),
        "K_discrete_state": ["x", "x_dot", "alpha", "alpha_dot", "u_prev"],
        "eigenvalues_continuous": _complex_list(design.eig_continuous),
        "eigenvalues_discrete_z": _complex_list(design.eig_discrete),
        "eigenvalues_discrete_s": _complex_list(design.eig_discrete_s[np.isfinite(design.eig_discrete_s)]),
        "slowest_decay_per_s": design.slowest_decay_per_s,
        "velocity_filter_hz": config.velocity_filter_hz,
        "estimator": config.estimator,
        "eigenvalues_with_estimator_z": _complex_list(loop_eig),
        "eigenvalues_with_estimator_s": _complex_list(z_to_s(loop_eig, design.period_s)),
        "stable_state_feedback": design.stable,
        "stable": stable,
        "verdict": "stable" if stable else "unstable",
        "delay_margin_s": finite_or_none(design.delay_margin_s),
        "delay_margin_samples": finite_or_none(design.delay_margin_s * design.rate_hz),
        "delay_margin_continuous_s": finite_or_none(design.delay_margin_continuous_s),
    }


def _matrix(rows) -> str:
    import numpy as np

    return "\n".join("  [" + "  ".join(f"{v:+10.4f}" for v in row) + " ]" for row in np.atleast_2d(rows))


def _eig(values) -> str:
    return ", ".join(f"{v.real:+.3f}{v.imag:+.3f}j" if abs(v.imag) > 1e-12 else f"{v.real:+.3f}" for v in values)


def preflight(args, design, config):
    """The pre-flight (`rig.control.preflight`) with the rig config's velocity clip and the
    half-span given or the simulator's travel less the rig config's margin; (Preflight, half-span source)."""
    from rig import configuration
    from rig.configuration import RigConfig, SimConfig
    from rig.control.preflight import run_preflight

    rig_config = configuration.load(getattr(args, "config", None), RigConfig, default_name="rig")
    half_span = args.half_span
    where = "given by --half-span"
    if half_span is None:
        sim = configuration.load(None, SimConfig, default_name="sim")
        half_span = 0.5 * (sim.travel_max_m - sim.travel_min_m) - rig_config.travel_margin_m
        where = "half the simulator's travel less the rig config's travel margin: give --half-span for another rig"
    if not (math.isfinite(half_span) and half_span > 0):
        raise UsageError(f"--half-span {half_span:g}: must be a positive number of metres")
    results = None
    if args.params is not None:
        from rig.results import load_results

        results = load_results(args.params)
    schedule = None
    if args.swing_up:
        from rig.control.schedule import schedule_for
        from rig.control.swingup import swing_up_plant

        swing_plant = (swing_up_plant(results, source=args.params) if results is not None
                       else swing_up_plant(nominal=config.nominal_plant.parameters()))
        schedule = schedule_for(design, config)
    else:
        swing_plant = None
    found = run_preflight(
        design, config, half_span_m=half_span, velocity_limit_m_s=rig_config.max_velocity_m_s, results=results, source=args.params,
        swing_up=args.swing_up, swing_plant=swing_plant, schedule=schedule,
    )
    return found, where


def run(args) -> int:
    import numpy as np

    from rig.control.design import loop_verdict, z_to_s

    design, config, source = design_from_args(args)
    with numerics_checked(args.params):
        stable, loop_eig = loop_verdict(design, config)
        summary = design_summary(design, source, config) if args.json else None
        found, span_source = preflight(args, design, config)
    refusal = found.refusal()
    if args.json:
        summary["preflight"] = {**found.to_json(), "half_span_source": span_source}
        print(json.dumps(summary))
        return 0 if stable and refusal is None else 1
    p = design.params
    s_eig = design.eig_discrete_s[np.isfinite(design.eig_discrete_s)]
    print(f"plant from {source}")
    print(
        f"  stiffness {p.stiffness_per_s2:.4f} 1/s^2 (l = {p.equivalent_length_m:.4f} m), drive {p.drive_per_s:.4f} 1/s, "
        f"viscous {p.viscous_per_s:.4f} 1/s (cubic {p.cubic_s_rad2:.4f} s/rad^2: no effect on the linearisation)"
    )
    print("state [x, x', alpha, alpha'] (m, m/s, rad, rad/s), input u = commanded cart velocity (m/s)")
    print("A =\n" + _matrix(design.A))
    print("B =\n" + _matrix(design.B.T))
    print(f"Q = diag{tuple(design.q)}, R = {design.r:g}")
    print("continuous LQR  K =\n" + _matrix(design.K_continuous))
    print(f"  closed-loop eigenvalues (1/s): {_eig(design.eig_continuous)}")
    print(f"  delay margin {design.delay_margin_continuous_s * 1e3:.1f} ms")
    print(f"discrete LQR at {design.rate_hz:g} Hz (ZOH, one-sample delay), u_k = -K [x, x', alpha, alpha', u_prev]  K =")
    print(_matrix(design.K_discrete))
    print(f"  closed-loop eigenvalues (z): {_eig(design.eig_discrete)}")
    print(f"  as ln(z)/T (1/s): {_eig(s_eig)}")
    print(f"  slowest mode decays at {design.slowest_decay_per_s:.3f} 1/s")
    print(f"  delay margin {design.delay_margin_s * 1e3:.1f} ms ({design.delay_margin_s * design.rate_hz:.1f} samples) beyond the one modelled")
    print(f"with the estimator ({_estimator_text(config)}), the loop as it runs:")
    print(f"  eigenvalues as ln(z)/T (1/s): {_eig(sorted(z_to_s(loop_eig, design.period_s), key=lambda v: -v.real)[:4])} (slowest four)")
    print(f"  largest |z| {float(np.max(np.abs(loop_eig))):.5f}")
    for line in found.lines():
        print(line)
    print(f"  (safe half-span {found.half_span_m:.3f} m: {span_source})")
    if refusal is not None:
        print(f"verdict: REFUSED ({'stable' if stable else 'unstable'}, but {refusal})")
        return 1
    print(f"verdict: {'STABLE' if stable else 'UNSTABLE'}")
    return 0 if stable else 1
