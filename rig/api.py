"""The public Python API: what a researcher calls from a notebook, re-exported by `rig`.

Each function is a thin, documented entry to the library packages (`rig.connect`,
`rig.records`, `rig.identify`, `rig.diagnose`, `rig.control`, `rig.results`), with the
same behaviour and errors as the commands that use them. Units are SI throughout:
seconds, metres, radians (encoder frame: 0 = hanging, pi = upright).

Failure modes: every function raises the `rig.errors` tree, whose classes also derive
from the built-ins (`UsageError` is a `ValueError`, `RigConnectionError` a
`ConnectionError`, ...), with messages that say the likely cause.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

if TYPE_CHECKING:
    from rig.control.design import Design
    from rig.interface import Rig
    from rig.plant import PlantParameters
    from rig.series import Record


def open_rig(port: str | None = None, *, sim: bool = False, rig_config=None, sim_config=None, sim_firmware=None) -> Rig:
    """Connect to a rig: hardware on a serial port, or the simulated rig in this process.

    Parameters
    ----------
    port : str, optional
        A serial device (``/dev/ttyUSB0``), a pyserial URL, or the pty that
        ``rig sim --pty`` prints. Give exactly one of `port` and `sim`.
    sim : bool, default False
        The simulated rig in this process, on a virtual clock: sleeping on
        ``rig.clock`` advances the simulation, so 10 s of rig time take a fraction of a
        second.
    rig_config : rig.configuration.RigConfig, optional
        The host's limits (velocity clip, travel margin, answer timeout); default
        ``RigConfig()``, the values of configs/rig.yaml.
    sim_config : rig.configuration.SimConfig, optional
        The simulated plant and device (with `sim`); default ``SimConfig()``.
    sim_firmware : {"python", "c"}, optional
        The simulated rig's device logic (with `sim`): the Python state machine or the C
        firmware core of firmware/ (built on first use with the system's C compiler);
        default: `sim_config`'s ``firmware``.

    Returns
    -------
    Rig
        The connected rig. Use it in a ``with`` block: leaving it zeroes the drive and
        closes the link. ``rig.simulator`` holds the simulator's own controls (None on
        hardware).

    Raises
    ------
    UsageError
        Neither or both of `port` and `sim` given, or `sim_firmware` without `sim`.
    rig.sim.cbuild.CFirmwareUnavailable
        The C device was asked for and cannot be built here (no C compiler).
    RigConnectionError
        No such port, the port is busy, or the device does not answer the handshake.
    ProtocolError
        The device speaks another protocol version.
    """
    from rig.connect import open_rig as connect

    return connect(port, sim=sim, rig_config=rig_config, sim_config=sim_config, sim_firmware=sim_firmware)


def record_free_vibration(rig: Rig, path: str | Path, *, duration_s: float | None = None, note: str = "", overwrite: bool = False) -> dict:
    """Record one clamped free vibration on ``rig`` into the MCAP file ``path``.

    The cart is clamped; the simulated rig lifts the bar itself (to the sim config's
    hold angle) and lets go, on hardware the operator lifts it, holds it still and lets
    go. Recording ends when the swing has decayed into the noise, or `duration_s` after
    the release; the cart is unclamped.

    Parameters
    ----------
    rig : Rig
        An open rig (`open_rig`).
    path : str or Path
        The ``.mcap`` file to write; its folder is created if missing.
    duration_s : float, optional
        Seconds to record after the release (default: until decayed, at most the record
        config's max_duration_s).
    note : str
        Stored in the log's metadata.
    overwrite : bool, default False
        Replace an existing file.

    Returns
    -------
    dict
        The summary ``rig record --json`` prints: path, samples, rate_hz, duration_s,
        ended, amplitudes, noise, link counters.

    Raises
    ------
    LogPathError
        The file exists (without `overwrite`) or cannot be created.
    ReleaseTimeout
        Nobody released the bar within the record config's release_timeout_s.
    RigConnectionError
        The rig was lost (the file holds what arrived and is valid).
    """
    from rig.configuration import SimConfig
    from rig.errors import LogPathError
    from rig.logio.writer import path_error
    from rig.record import FREE_VIBRATION, RecordConfig, record

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise LogPathError(f"{path}: cannot create it: {path.parent} (or a part of it) is a file, not a directory") from None
    except OSError as exc:
        raise path_error(path, exc) from None
    config = RecordConfig()
    return record(
        rig,
        path,
        kind=FREE_VIBRATION,
        config=config,
        duration_s=duration_s,
        sim_hold_angle_rad=SimConfig().hold_angle_rad,
        note=note,
        overwrite=overwrite,
    )


def load_record(path: str | Path, *, require_angle: bool = True) -> Record:
    """Read a recording (CSV with columns ``t,theta[,u,x,v]``, or an MCAP log of ``rig record``).

    Parameters
    ----------
    path : str or Path
        The file. ``.mcap`` files are read as `rig record` logs (the free vibration from
        the release on); anything else as CSV (t in s, theta in rad from hanging: 0
        hanging, pi upright; a column ``alpha``, as earlier releases wrote it, is read as
        theta when there is no ``theta``).
    require_angle : bool, default True
        False accepts drive data without an angle column (``t,u,x``).

    Returns
    -------
    Record
        Arrays ``t`` (s), ``theta`` (rad from hanging) and, where present, ``u`` (m/s),
        ``x`` (m), ``v`` (m/s).

    Raises
    ------
    DataError
        The file cannot be read or used (missing columns, NaNs, time not increasing,
        too short, no motion, a damaged or cut-off MCAP file); the message names the
        file and the place.
    """
    from rig.records import load_record as load

    return load(path, require_angle=require_angle)


def identify_record(
    record: Record,
    models: Sequence[str] = ("linear", "coulomb", "cubic"),
    *,
    length_m: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    method: str = "default",
    progress: Callable[[str], None] | None = None,
):
    """Fit the paper's friction models (linear, Coulomb, cubic) to a free vibration.

    Parameters
    ----------
    record : Record
        The recording (`load_record`); the free-vibration window is found unless
        `start_s`/`end_s` give it.
    models : sequence of str, default ("linear", "coulomb", "cubic")
        Which models to fit.
    length_m : float, optional
        Fix the stiffness to k = 3g/(2 length_m) (a uniform bar of that length, m);
        default: k is fitted.
    start_s, end_s : float, optional
        The window, s.
    method : {"default", "paper"}
        ``"paper"`` runs the published procedure as written (slow; for comparison).
    progress : callable, optional
        Called with one status line per stage.

    Returns
    -------
    rig.identify.models.Identification
        ``.models[name]`` holds each model's ``params`` (stiffness, viscous and coulomb or
        cubic, as `rig.parameters` names them), ``stderr``, ``sigma`` (rad) and ``k`` (1/s^2); ``.to_json()`` is the ``rig identify --json`` object.

    Raises
    ------
    DataError
        No usable window, too few samples, or no model fits.
    UsageError
        An unknown model or method, or a bad length.
    """
    from rig.identify.models import identify_record as identify

    return identify(record, models, length_m=length_m, start_s=start_s, end_s=end_s, method=method, progress=progress)


def diagnose_record(
    record: Record,
    *,
    model: str = "linear",
    length_m: float | None = None,
    jobs: int | None = None,
    progress: Callable[[str], None] | None = None,
):
    """Find what a friction model misses in a free vibration, name the effect, add it.

    Parameters
    ----------
    record : Record
        The recording (`load_record`).
    model : str, default "linear"
        The starting model ("linear", "coulomb" or "cubic").
    length_m : float, optional
        Fix the stiffness to 3g/(2 length_m), m; default: fitted (then a wrong stiffness
        is not a candidate).
    jobs : int, optional
        Worker processes for the candidate fits (default: one per core on long records);
        the result is the same whatever it is.
    progress : callable, optional
        Called with one line per stage.

    Returns
    -------
    rig.diagnose.workflow.Diagnosis
        ``.steps`` (each effect named, with its evidence), ``.final_fit``; ``.to_json()``
        is the ``rig diagnose --json`` object.

    Raises
    ------
    DataError
        No usable window in the record.
    UsageError
        An unknown starting model, a bad length or jobs value.
    """
    from rig.diagnose.workflow import diagnose

    return diagnose(record, model=model, length_m=length_m, jobs=jobs, progress=progress)


def load_results(path: str | Path):
    """Read a results file written by ``rig identify --out``.

    Parameters
    ----------
    path : str or Path
        The YAML results file.

    Returns
    -------
    rig.results.IdentifiedParameters
        ``.parameters()`` gives the `PlantParameters` of its plant section (the cubic
        model for the LQR); ``.fits`` every model's parameters and standard errors.

    Raises
    ------
    ConfigError
        Missing file, bad YAML, unknown keys or wrong types (the message names the key).
    """
    from rig.results import load_results as load

    return load(path)


def plant_of(source) -> PlantParameters:
    """The `PlantParameters` a design starts from, out of what the API returns.

    ``source`` may be `PlantParameters`; a results file's contents (`load_results`: its
    plant section, the cubic model); an `Identification` (`identify_record`: its cubic
    model, else its linear one; Coulomb friction cannot be linearised); or one
    `ModelResult` of it. `UsageError` names what was given otherwise, `ModelError` when
    the identification holds only a Coulomb model.
    """
    from rig.errors import ModelError, UsageError
    from rig.identify.models import Identification, ModelResult
    from rig.plant import PlantParameters
    from rig.results import IdentifiedParameters

    if isinstance(source, PlantParameters):
        return source
    if isinstance(source, IdentifiedParameters):
        return source.parameters()
    if isinstance(source, ModelResult):
        return source.plant_parameters()
    if isinstance(source, Identification):
        for name in ("cubic", "linear"):
            if name in source.models:
                return source.models[name].plant_parameters()
        raise ModelError(
            f"the identification holds only the {', '.join(source.models)} model: Coulomb friction cannot be "
            "linearised at upright; identify the cubic (or linear) model too: models=('coulomb', 'cubic')"
        )
    raise UsageError(
        f"design_lqr: cannot design from a {type(source).__name__}: give PlantParameters, load_results(path), "
        "identify_record(record) or one of its models"
    )


def design_lqr(params, *, rate_hz: float | None = None, q: Sequence[float] | None = None, r: float | None = None) -> Design:
    """Design the balance controller: LQR on the linearisation of eqs. (1)-(2) at upright.

    Parameters
    ----------
    params : PlantParameters, IdentifiedParameters, Identification or ModelResult
        The plant, with smooth friction (linear or cubic: its slope at zero velocity is
        what the linearisation sees): ``load_results(path)``, ``identify_record(record)``
        (its cubic model) or one of its ``.models[name]``, or `PlantParameters` (see
        `plant_of`).
    rate_hz : float, optional
        The loop rate the discrete design is for, Hz (default: rate_hz of
        configs/balance.yaml, 1000).
    q : sequence of 4 floats, optional
        State weights on [x - x_ref, x', alpha, alpha'] (alpha from upright; default:
        the balance config's).
    r : float, optional
        Weight on the command u (default: the balance config's).

    Returns
    -------
    Design
        ``K_continuous`` (1x4), ``K_discrete`` (1x5, with the previous command as the
        fifth state: the one-sample delay), eigenvalues, ``stable`` and the delay margin;
        python-control `StateSpace` views: ``plant_continuous``, ``plant_discrete``,
        ``closed_loop_continuous``, ``closed_loop_discrete``.

    Raises
    ------
    ModelError
        The friction has a Coulomb or Stribeck term (not differentiable at zero speed),
        or the LQR has no solution.
    UsageError
        A bad rate, Q or R, or a `params` of another type.
    """
    from rig.control.config import BalanceConfig
    from rig.control.design import design_lqr as design

    defaults = BalanceConfig()
    return design(
        plant_of(params),
        defaults.rate_hz if rate_hz is None else rate_hz,
        defaults.design.q if q is None else q,
        defaults.design.r if r is None else r,
    )
