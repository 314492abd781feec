"""The C firmware core as the simulated rig's device logic, through ctypes.

`CFirmware` is a `rig.sim.firmware.Firmware` that runs firmware/src/rig_device.c (the
simulator build, built and loaded by `rig.sim.cbuild`) on a `rig.sim.board.SimulatedBoard`:
before each call into C the board's inputs are handed over (firmware/sim/rig_sim.h), and
the core's outputs, frames and simulator commands come back as callbacks, at the moment
the core makes them, to the board's HAL methods, which are the same ones the Python
firmware calls. A callback that changes an input (a quick stop zeroes the measured
velocity, SimFault presses the e-stop button) hands the inputs over again before it
returns, so the core reads what the Python firmware would read.

Failure modes: `rig.sim.cbuild.CFirmwareUnavailable` when the library cannot be built or
loaded; ValueError if the core refuses the configuration (rig_device_init). An exception
raised inside a callback (a bug, or Ctrl-C) is kept and raised again when the call into C
returns, not lost in ctypes.
"""

from __future__ import annotations

import ctypes

from rig.sim import cbuild
from rig.sim.firmware import COUNTER_NAMES, Firmware, FirmwareConfig, Observation

_OUTPUT_FN = ctypes.CFUNCTYPE(ctypes.c_bool, ctypes.c_int32, ctypes.c_int32)
_WRITE_FN = ctypes.CFUNCTYPE(ctypes.c_bool, ctypes.POINTER(ctypes.c_uint8), ctypes.c_uint32)
_COMMAND_FN = ctypes.CFUNCTYPE(None, ctypes.c_uint8, ctypes.c_int32, ctypes.c_int32, ctypes.c_int32)
_INPUTS = (ctypes.c_uint64, ctypes.c_int32, ctypes.c_int32, ctypes.c_int32, ctypes.c_uint32)
_OUT_VELOCITY, _OUT_QUICK_STOP, _OUT_CLAMP, _OUT_ENABLE = 0, 1, 2, 3
_OBSERVED = 11


class _Settings(ctypes.Structure):
    """rig_sim_settings (firmware/sim/rig_sim.h)."""

    _fields_ = [("features", ctypes.c_uint16), ("stop_hold_ms", ctypes.c_uint16),
                ("sample_window_us", ctypes.c_uint32), ("output_refresh_ms", ctypes.c_uint16),
                ("loop_rate_count", ctypes.c_uint8), ("loop_rates_hz", ctypes.c_uint16 * 8),
                ("max_link_grace_ms", ctypes.c_uint16)]

_declared: set[int] = set()


def _library() -> ctypes.PyDLL:
    """The loaded core, with its functions' types declared (once)."""
    lib = cbuild.load_library()
    if id(lib) not in _declared:
        p = ctypes.c_void_p
        lib.rig_sim_size.restype = ctypes.c_size_t
        lib.rig_sim_size.argtypes = []
        lib.rig_sim_init.restype = ctypes.c_bool
        lib.rig_sim_init.argtypes = [p, ctypes.c_char_p, ctypes.c_uint32, ctypes.c_int32, ctypes.c_int32, ctypes.c_int32,
                                     ctypes.c_uint16, ctypes.c_uint8, ctypes.POINTER(ctypes.c_uint16),
                                     ctypes.POINTER(_Settings), _OUTPUT_FN, _WRITE_FN, _COMMAND_FN]
        lib.rig_sim_inputs.restype = None
        lib.rig_sim_inputs.argtypes = [p, *_INPUTS]
        lib.rig_sim_receive.restype = None
        lib.rig_sim_receive.argtypes = [p, ctypes.c_char_p, ctypes.c_size_t]
        lib.rig_sim_poll.restype = ctypes.c_uint64
        lib.rig_sim_poll.argtypes = [p, *_INPUTS]
        lib.rig_sim_observe.restype = None
        lib.rig_sim_observe.argtypes = [p, ctypes.POINTER(ctypes.c_int64)]
        lib.rig_sim_observe_loop.restype = None
        lib.rig_sim_observe_loop.argtypes = [p, ctypes.POINTER(ctypes.c_int64)]
        lib.rig_sim_estimates.restype = None
        lib.rig_sim_estimates.argtypes = [p, ctypes.POINTER(ctypes.c_int32)]
        lib.rig_sim_counters.restype = None
        lib.rig_sim_counters.argtypes = [p, ctypes.POINTER(ctypes.c_uint32)]
        _declared.add(id(lib))
    return lib


class CFirmware(Firmware):
    """The C core on a simulated board (see the module docstring)."""

    name = "c"

    def __init__(self, hal, config: FirmwareConfig):
        lib = _library()
        self.hal = hal
        self.config = config
        self._lib = lib
        self._memory = (ctypes.c_uint64 * ((lib.rig_sim_size() + 7) // 8))()  # 8-byte aligned
        self._address = ctypes.addressof(self._memory)
        self._errors: list[BaseException] = []
        self._observed = (ctypes.c_int64 * _OBSERVED)()
        self._counted = (ctypes.c_uint32 * len(COUNTER_NAMES))()
        # the callbacks must live as long as the device
        self._callbacks = (_OUTPUT_FN(self._on_output), _WRITE_FN(self._on_write), _COMMAND_FN(self._on_command))
        rates = (ctypes.c_uint16 * max(1, len(config.rates_hz)))(*config.rates_hz)
        firmware_id = config.firmware_id.encode("ascii").ljust(16, b"\0")
        loop_rates = (ctypes.c_uint16 * 8)(*config.loop_rates_hz)
        settings = _Settings(config.features, config.stop_hold_ms, config.sample_window_us, config.output_refresh_ms,
                             len(config.loop_rates_hz), loop_rates, config.max_link_grace_ms)
        self._has_loop = bool(config.loop_rates_hz)
        self._loop_observed = (ctypes.c_int64 * 26)()
        self._estimates = (ctypes.c_int32 * 8)()
        accepted = lib.rig_sim_init(
            self._address, firmware_id, config.counts_per_turn, config.travel_min_um, config.travel_max_um,
            config.max_velocity_um_s, config.watchdog_ms, len(config.rates_hz), rates, ctypes.byref(settings),
            *self._callbacks,
        )
        self._raise_kept()
        if not accepted:
            raise ValueError(f"the C firmware core refuses the configuration {config}")
        lib.rig_sim_inputs(self._address, *hal.hal_inputs())
        self._poll = lib.rig_sim_poll
        self._receive = lib.rig_sim_receive

    # -- calls into C ------------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        self._lib.rig_sim_inputs(self._address, *self.hal.hal_inputs())
        self._receive(self._address, data, len(data))
        if self._errors:
            self._raise_kept()

    def poll(self) -> None:
        self._poll(self._address, *self.hal.hal_inputs())
        if self._errors:
            self._raise_kept()

    def observe(self) -> Observation:
        out = self._observed
        self._resync()  # the inputs now, as the Python device reads them (a stalled poll left them old)
        self._lib.rig_sim_observe(self._address, out)
        return Observation(int(out[0]), int(out[1]), int(out[2]), int(out[3]), int(out[4]), int(out[5]), bool(out[6]),
                           bool(out[7]), int(out[8]), int(out[9]), int(out[10]), self._loop_state())

    def _loop_state(self) -> tuple:
        """`rig.sim.loop.DeviceLoop.equal_state`, the next tick's time and the owed report, from C."""
        if not self._has_loop:
            return ()
        out = self._loop_observed
        self._lib.rig_sim_observe_loop(self._address, out)
        self._lib.rig_sim_estimates(self._address, self._estimates)
        v = [int(x) for x in out]
        e = [int(x) for x in self._estimates]
        v[7] = bool(v[7])
        v[25] = bool(v[25])
        return (*v[:19], tuple(e[:4]), tuple(e[4:]), *v[21:])

    def counters(self) -> dict[str, int]:
        self._lib.rig_sim_counters(self._address, self._counted)
        return dict(zip(COUNTER_NAMES, self._counted))

    def _raise_kept(self) -> None:
        if self._errors:
            error = self._errors[0]
            self._errors.clear()
            raise error

    # -- callbacks from C --------------------------------------------------------------
    def _resync(self) -> None:
        """The inputs again: the HAL call just made may have changed them."""
        self._lib.rig_sim_inputs(self._address, *self.hal.hal_inputs())

    def _on_output(self, output: int, value: int) -> bool:
        """An output write; False (the hardware reported it failed) when the board's HAL
        method returns False, as the Python firmware reads it."""
        try:
            if output == _OUT_VELOCITY:
                done = self.hal.set_drive_velocity(value)
            elif output == _OUT_QUICK_STOP:
                done = self.hal.set_quick_stop(bool(value))
            elif output == _OUT_CLAMP:
                done = self.hal.set_clamp(bool(value))
            else:
                done = self.hal.set_drive_enable(bool(value))
            self._resync()
            return done is not False
        except BaseException as exc:  # raised again when the call into C returns
            self._errors.append(exc)
            return True

    def _on_write(self, frame, length: int) -> bool:
        try:
            return self.hal.transmit(ctypes.string_at(frame, length)) is not False
        except BaseException as exc:
            self._errors.append(exc)
            return True

    def _on_command(self, msg_type: int, a: int, b: int, encoder_zero: int) -> None:
        try:
            self.hal.sim_command(msg_type, a, b, encoder_zero)
            self._resync()
        except BaseException as exc:
            self._errors.append(exc)
