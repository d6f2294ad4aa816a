"""The inference node: sensor frames in, COMMAND frames out, fail-safe on bad or missing data.

In: a python-can bus carrying the DBC's sensor frames and a `Backend`. Out: one COMMAND frame per
complete sample (echoing its seq), a HEARTBEAT every `heartbeat_period_s`, and `NodeCounters`.
A sample is complete when all its classic frames with one counter are in (or its FD frame). Torque is
gain x moment x body mass, saturated and slew-rate limited. Malformed frames are counted, never raised.
The node's receive loop runs in its own thread and blocks on `bus.recv`.

End-to-end checks, on the model of the AUTOSAR E2E receiver (docs/contracts.md):
- a frame must have its identifier's format (11-bit, classic or FD as configured) and length, and pass
  its CRC, which covers the data ID and, for the classic frames that carry only the counter's low byte,
  its high byte as the node unwraps it (so a frame replayed 256 .. 65535 samples later fails);
- counter window: a frame more than `max_counter_delta` samples ahead of the newest accepted one is
  rejected (wrong sequence); one at or behind an answered sample, or more than MAX_BEHIND behind the
  newest, is never used (repeated or late). Only while
  the data is stale does the node resynchronise on an ENCODER or FD frame (they carry the whole counter)
  outside the window, e.g. after the sender restarted;
- receive state machine: NODATA (nothing yet) -> INIT (good samples, fewer than `recovery_samples`) ->
  VALID (torque) -> INVALID on any fault (a CRC or format failure, a counter gap or resync, a stale
  spell, a backend fault) -> VALID again on the `recovery_samples`-th consecutive good sample, never
  later. A good sample: complete, its counter one more than the previous answered sample's, no fault
  since it. Until then the node sends the estimate with zero torque and the fault's flag, or
  `recovering` once the faults are over.

A stateful backend (a temporal model such as the TCN: `window` > 1 samples and `reset()`,
`backends.StatefulBackend`) keeps its window of past samples between calls. Any fault breaks that
history: the node resets the backend before the next sample goes in (a flagged sample: counter gap,
resync, CRC or format failure; or the first sample after a stale spell or a backend fault), and torque
needs max(recovery_samples, window) consecutive good samples, so the fail-safe holds it at zero until
the window holds only samples after the fault (64 samples = 320 ms at 200 Hz for the default TCN).

Frame accounting (so injected faults can be counted back exactly): frames are ranked in sending order
(seq, then position in the sample). A frame is *duplicated* if its (frame, seq) was already received;
*out of order* if exactly one frame that follows it arrived before it (two neighbours swapped); *late*
if two or more did (it was held up); *dropped* if its sample leaves the `history` window without it
and it never turns up later (net of frames that failed CRC or were malformed). A frame of a sample
older than the last one answered is kept for the accounting but never answered: the node does not go
back in time.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import numpy as np

from can_bridge.backends import HEARTBEAT_CODES, Backend, StatefulBackend
from can_bridge.codec import CommandCodec, Frame, FrameCodec, SensorCodec
from can_bridge.realtime import realtime_thread
from toolchain.errors import ToolchainError

INIT, RUN, FAILSAFE = 0, 1, 2  # HEARTBEAT node_state (VAL_ table of exo.dbc)
E2E_STATES = ("NODATA", "INIT", "VALID", "INVALID")  # the receive state machine
_NODATA, _INIT, _VALID, _INVALID = range(4)
_NODE_STATE = (INIT, INIT, RUN, FAILSAFE)  # HEARTBEAT node_state of each E2E state
# How many samples behind the history window a missing frame is still recognised when it turns up
# (history + this < 128, the reach of the 8-bit seq unwrap).
_MISSED_SAMPLES = 60
# A frame more than this many samples behind the newest is counted but never used. With the window ahead
# (max_counter_delta) the samples a frame can go into span fewer than 32 counters, and a 1..3-bit error in
# a counter's low byte that moves it into another block of 256 (another folded high byte) moves it by 32
# or more: so a frame from that span keeps the CRC's Hamming distance through the reconstruction.
MAX_BEHIND = 16
MAX_AHEAD = 31 - MAX_BEHIND


@dataclass
class ActuatorConfig:
    gain: float = 0.2                   # assistance as a fraction of the biological moment
    body_mass_kg: float = 75.0
    max_torque_nm: float = 40.0         # saturation, both directions
    max_rate_nm_per_s: float = 2000.0   # slew-rate limit


@dataclass
class NodeConfig:
    sample_rate_hz: float = 200.0       # nominal; the rate limit's time step per seq
    fd: bool = False                    # expect the FD frame instead of the five classic frames
    stale_timeout_s: float = 0.02       # no complete sample for this long -> zero torque, stale flag
    heartbeat_period_s: float = 0.1
    history: int = 64                   # samples kept for duplicate / late detection
    max_counter_delta: int = 8          # accept frames at most this many samples ahead of the newest
    recovery_samples: int = 2           # consecutive good samples before torque, at start and after a fault
    realtime_priority: int = 0          # SCHED_FIFO priority of the node thread (0 = normal scheduling)
    cpu: int | None = None              # pin the node thread to this CPU (None = anywhere)


@dataclass
class NodeCounters:
    frames: int = 0
    samples: int = 0
    commands: int = 0
    failsafe_commands: int = 0
    heartbeats: int = 0
    crc_failed: int = 0
    missing: int = 0
    duplicated: int = 0
    out_of_order: int = 0
    late: int = 0
    malformed: int = 0
    wrong_format: int = 0      # our identifier, but 29-bit or the other frame format: fails the data ID
    wrong_sequence: int = 0    # counter beyond the window
    unsynced: int = 0          # classic frames before the first ENCODER frame gave the counter's high byte
    resyncs: int = 0
    recovering_commands: int = 0
    taken: int = 0             # frames whose data went into a sample not yet answered
    ignored: int = 0
    seq_gaps: int = 0
    stale_events: int = 0
    backend_faults: int = 0
    saturated: int = 0
    rate_limited: int = 0

    @property
    def dropped(self) -> int:
        return max(self.missing - self.crc_failed - self.malformed, 0)

    def as_dict(self) -> dict[str, int]:
        d = {k: int(v) for k, v in self.__dict__.items()}
        d["dropped"] = self.dropped
        return d


class TorqueShaper:
    """gain x moment x mass -> saturated, slew-rate limited torque [Nm], with its status flags."""

    def __init__(self, cfg: ActuatorConfig, flags: dict[str, int]) -> None:
        if cfg.max_torque_nm <= 0 or cfg.max_rate_nm_per_s <= 0 or cfg.body_mass_kg <= 0:
            raise ToolchainError(f"actuator config {cfg}: max torque, max rate and body mass must be > 0")
        self.cfg = cfg
        self._k = cfg.gain * cfg.body_mass_kg
        self._sat, self._lim = flags["saturated"], flags["rate_limited"]
        self.torque = 0.0

    def reset(self) -> None:
        self.torque = 0.0

    def step(self, moment: float, dt: float) -> tuple[float, int]:
        flags = 0
        target = self._k * moment
        limit = self.cfg.max_torque_nm
        if target > limit or target < -limit:
            target = limit if target > 0 else -limit
            flags |= self._sat
        step = self.cfg.max_rate_nm_per_s * dt
        if target - self.torque > step:
            target, flags = self.torque + step, flags | self._lim
        elif self.torque - target > step:
            target, flags = self.torque - step, flags | self._lim
        self.torque = target
        return target, flags


class InferenceNode:
    """Receive loop + reassembly + backend + torque + COMMAND/HEARTBEAT. `start()`, then `stop()`."""

    def __init__(self, bus: can.BusABC, backend: Backend, config: NodeConfig | None = None,
                 actuator: ActuatorConfig | None = None, codec: SensorCodec | None = None) -> None:
        self.bus = bus
        self.backend = backend
        self.cfg = config or NodeConfig()
        self.codec = codec or SensorCodec()
        self.command = CommandCodec(self.codec.dbc)
        self.heartbeat_codec = FrameCodec(self.codec.dbc.heartbeat)
        self.shaper = TorqueShaper(actuator or ActuatorConfig(), self.command.flags)
        self.counters = NodeCounters()
        self.compute_ns: list[int] = []
        f = self.command.flags
        self._f_stale, self._f_crc = f["stale"], f["crc_error"]
        self._f_gap, self._f_backend = f["seq_gap"], f["backend_fault"]
        self._f_recovering = f["recovering"]
        if not 1 <= self.cfg.max_counter_delta <= MAX_AHEAD or self.cfg.recovery_samples < 1:
            raise ToolchainError(f"node config: max_counter_delta={self.cfg.max_counter_delta} must be 1 .. "
                                 f"{MAX_AHEAD} and recovery_samples={self.cfg.recovery_samples} >= 1")
        fd_id = self.codec.fd.frame_id
        crcs = {c.frame_id: c.crc for c in (*self.codec.classic, self.codec.fd)}
        # frame id -> (position in the sample, first input, number of inputs, struct, index of the counter's
        # high byte in the payload or None, the counter's modulus - 1 and half the modulus, CRC check)
        self._layout = {fid: (pos, first, n, st, high, *((0xFFFF, 0x8000) if high is not None else (0xFF, 0x80)),
                              crcs[fid].check)
                        for fid, (pos, first, n, st, high) in self.codec.layout.items()
                        if (fid == fd_id) == self.cfg.fd}
        self._low = 2 if self.cfg.fd else 1  # payload index of the counter's low byte
        self._fd = self.cfg.fd
        self._ahead = self.cfg.max_counter_delta
        window = backend.window if isinstance(backend, StatefulBackend) else 1
        if window < 1:
            raise ToolchainError(f"node: backend {backend.label} has window {window}; it must be >= 1")
        self._stateful = backend if isinstance(backend, StatefulBackend) and window > 1 else None
        self._recovery = max(self.cfg.recovery_samples, window)
        self._restart_window = False       # a stale spell or backend fault broke a stateful backend's history
        self._full = 1 if self.cfg.fd else (1 << len(self.codec.classic)) - 1
        self._per_sample = bin(self._full).count("1")
        self._period = 1.0 / self.cfg.sample_rate_hz
        self._stale_ns = int(self.cfg.stale_timeout_s * 1e9)
        self._hb_ns = int(self.cfg.heartbeat_period_s * 1e9)
        self._slots: dict[int, list] = {}  # unwrapped seq -> [mask, raw(list of 14 ints)]
        self._newest: int | None = None    # highest unwrapped seq seen
        self._final_next = 0               # next unwrapped seq to leave the history window
        self._missed: dict[int, None] = {} # seq * 8 + position of frames counted missing (rank order)
        self._max_rank: int | None = None   # highest frame rank (seq * frames per sample + position) seen
        self._last_u: int | None = None    # last processed sample
        self._last_seq = 0
        self._pending = 0                  # flags raised since the last command (CRC failure)
        self._stale_at = math.inf
        self._next_hb = math.inf           # set by start(); a node driven by hand sends no heartbeats
        self._e2e = _NODATA
        self._good_run = 0                 # consecutive good samples since the last fault
        self._resynced = False             # the counter base was reset: the next sample is not good
        self._in_stale = False
        self._hb_seq = 0
        self._raw = np.zeros(14, dtype=np.int16)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.realtime = False  # whether the node thread got real-time scheduling
        # called after each answered sample with (counter, inputs, torque): for fuzzing and tests
        self.on_sample: Callable[[int, list[int], float], None] | None = None

    # -- thread control --------------------------------------------------------------------------
    def arm(self, now_ns: int) -> None:
        """Start the heartbeat schedule at `now_ns` (a node driven on a clock of its own calls this
        instead of `start`)."""
        self._next_hb = now_ns + self._hb_ns

    def start(self) -> InferenceNode:
        self.arm(time.monotonic_ns())
        self._thread = threading.Thread(target=self._run, name="inference-node", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> NodeCounters:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self._finalize(self._newest + 1 if self._newest is not None else self._final_next)
        if isinstance(self._error, can.CanError):
            raise ToolchainError(f"inference node stopped on a bus error: {self._error}") from self._error
        if self._error is not None:
            raise RuntimeError("the inference node's loop failed") from self._error
        return self.counters

    def _run(self) -> None:
        with realtime_thread(self.cfg.realtime_priority, self.cfg.cpu) as self.realtime:
            self._loop()

    def _loop(self) -> None:
        recv, monotonic_ns = self.bus.recv, time.monotonic_ns
        try:
            while not self._stop.is_set():
                now = monotonic_ns()
                due = self.next_due_ns
                if now >= due:
                    self.on_timer(now)
                    continue
                msg = recv(min(due - now, 50_000_000) / 1e9)
                if msg is not None:
                    self.receive(msg, monotonic_ns())
        except Exception as exc:  # noqa: BLE001 - handed to the thread that calls stop()
            self._error = exc

    # -- frame handling ------------------------------------------------------------------------------
    def receive(self, msg: can.Message, now_ns: int) -> None:
        """`handle`, counting a frame it cannot read as malformed: whatever a frame holds, the loop goes on."""
        try:
            self.handle(msg, now_ns)
        except (ValueError, TypeError, IndexError, KeyError, OverflowError, ArithmeticError):
            self.counters.malformed += 1

    def handle(self, msg: can.Message, now_ns: int) -> None:
        c = self.counters
        lay = self._layout.get(msg.arbitration_id)
        if lay is None or msg.is_remote_frame or msg.is_error_frame:
            c.ignored += 1
            return
        c.frames += 1
        pos, first, n, st, high_at, mask, half, crc_ok = lay
        data = msg.data
        if msg.is_extended_id or (not msg.is_fd) == self._fd:
            c.wrong_format += 1  # its data ID differs in a format bit, which the CRC always detects
            self._pending |= self._f_crc
            return
        if len(data) != st.size:
            c.malformed += 1
            return
        ref = self._newest
        if high_at is not None:  # ENCODER / FD: the whole 16-bit counter is in the frame
            v = data[self._low] | data[high_at] << 8
        elif ref is None:
            c.unsynced += 1  # the high byte its CRC covers is not known yet
            return
        else:
            v = data[1]
        u = v if ref is None else ref + ((v - ref + half) & mask) - half  # `unwrap`, inline on the hot path
        if not crc_ok(data, (u >> 8) & 0xFF):
            c.crc_failed += 1
            self._pending |= self._f_crc
            return
        if ref is None:
            self._newest = ref = self._final_next = u
        else:
            outside = u > ref + self._ahead or u < self._final_next - _MISSED_SAMPLES
            if self._in_stale and high_at is not None and (
                    outside or (self._last_u is not None and u <= self._last_u)):
                self._resync(u)  # e.g. the sender restarted, or the counter went round while silent
                ref = u
            elif outside:
                c.wrong_sequence += 1
                return
        bit = 1 << pos
        if u < self._final_next:
            self._past_window(u, pos)
            return
        slot = self._slots.get(u)
        if slot is None:
            slot = self._slots[u] = [0, [0] * 14]
        if slot[0] & bit:
            c.duplicated += 1
            return
        slot[0] |= bit
        rank = u * self._per_sample + pos
        if self._max_rank is None or rank > self._max_rank:
            self._max_rank = rank
        elif self._max_rank - rank == 1:
            c.out_of_order += 1
        else:
            c.late += 1
        if (self._last_u is not None and u <= self._last_u) or u < ref - MAX_BEHIND:
            return  # its sample was passed over already, or is too far behind to be used
        if u > ref:
            self._newest = u
            if u - self.cfg.history > self._final_next:
                self._finalize(u - self.cfg.history)
        c.taken += 1
        slot[1][first:first + n] = st.unpack(data)[2:2 + n]
        if slot[0] == self._full:
            self._process(u, data[self._low], slot[1], now_ns)

    def _resync(self, u: int) -> None:
        """Take `u` as the new counter base (stale data and a whole counter outside the window). Ahead of the
        window the samples in between count as lost; behind it (the sender restarted) the counting starts
        over."""
        assert self._newest is not None
        self._finalize(max(u, self._newest + 1))
        self._slots.clear()
        if u <= self._newest:
            self._missed.clear()
        self._newest = self._final_next = u
        self._max_rank = None
        self._last_u = None
        self._resynced = True
        self.counters.resyncs += 1

    def _process(self, u: int, seq: int, raw: list[int], now_ns: int) -> None:
        c = self.counters
        c.samples += 1
        flags = self._pending
        self._pending = 0
        gap = self._resynced or (self._last_u is not None and u != self._last_u + 1)
        self._resynced = False
        if gap:
            c.seq_gaps += 1
            flags |= self._f_gap
        dt = (u - self._last_u) * self._period if self._last_u is not None else self._period
        self._raw[:] = raw
        t0 = time.perf_counter_ns()
        try:
            if self._stateful is not None and (flags or self._restart_window):
                self._stateful.reset()  # its history is broken: the window starts again at this sample
                self._restart_window = False
            moment = self.backend.infer(self._raw)
        except Exception:  # noqa: BLE001 - a failing backend must not take the loop down: fail safe instead
            moment = math.nan
        self.compute_ns.append(time.perf_counter_ns() - t0)
        if not math.isfinite(moment):
            c.backend_faults += 1
            flags |= self._f_backend
            moment = 0.0
            self._restart_window = True
        if flags:
            self._good_run = 0
            self._e2e = _INVALID
        elif self._e2e != _VALID:
            self._good_run += 1
            if self._good_run >= self._recovery:
                self._e2e = _VALID
            elif self._e2e == _NODATA:
                self._e2e = _INIT
        if self._e2e != _VALID:
            if not flags:
                flags = self._f_recovering
                c.recovering_commands += 1
            torque = 0.0
            self.shaper.reset()
        else:
            torque, shaped = self.shaper.step(moment, dt)
            flags |= shaped
            c.saturated += bool(shaped & self.command.flags["saturated"])
            c.rate_limited += bool(shaped & self.command.flags["rate_limited"])
        self._send(self.command.frame_id, self.command.encode(seq, moment, torque, flags))
        c.commands += 1
        if self.on_sample is not None:
            self.on_sample(u, raw, torque)
        self._last_u, self._last_seq = u, seq
        self._in_stale = False
        self._stale_at = now_ns + self._stale_ns

    @property
    def e2e_state(self) -> str:
        """The receive state machine's state: NODATA, INIT, VALID or INVALID."""
        return E2E_STATES[self._e2e]

    def _finalize(self, upto: int) -> None:
        """Samples below `upto` leave the history window: count their missing frames, and remember which
        they were for a while, so a frame that still turns up is counted late instead of dropped."""
        slots, full, per, missed = self._slots, self._full, self._per_sample, self._missed
        for u in range(self._final_next, upto):
            slot = slots.pop(u, None)
            mask = slot[0] & full if slot else 0
            for pos in range(per):
                if not mask & (1 << pos):
                    missed[u * 8 + pos] = None
                    self.counters.missing += 1
        self._final_next = max(self._final_next, upto)
        horizon = (self._final_next - _MISSED_SAMPLES) * 8
        while missed and next(iter(missed)) < horizon:  # insertion order = rank order
            del missed[next(iter(missed))]

    def _past_window(self, u: int, pos: int) -> None:
        """A frame of a sample that already left the history window."""
        key = u * 8 + pos
        if key in self._missed:
            del self._missed[key]
            self.counters.missing -= 1
            self.counters.late += 1
        else:
            self.counters.duplicated += 1

    @property
    def next_due_ns(self) -> float:
        """When `on_timer` is next due (monotonic ns; inf when nothing is): stale timeout or heartbeat."""
        return min(self._next_hb, self._stale_at)

    def on_timer(self, now_ns: int) -> None:
        """What is due at `now_ns`: a fail-safe command when the data went stale, a heartbeat. The loop
        calls it on the monotonic clock; tests call it (and `handle`) on a clock of their own."""
        if now_ns >= self._stale_at:
            self._enter_stale(now_ns)
        if now_ns >= self._next_hb:
            self._send_heartbeat()
            self._next_hb += self._hb_ns
            if self._next_hb <= now_ns:  # the loop was held up; do not burst
                self._next_hb = now_ns + self._hb_ns

    def _enter_stale(self, now_ns: int) -> None:
        c = self.counters
        if not self._in_stale:
            c.stale_events += 1
        self._in_stale = True
        self._restart_window = True
        self._good_run = 0
        if self._e2e != _NODATA:
            self._e2e = _INVALID
        self.shaper.reset()
        self._send(self.command.frame_id,
                   self.command.encode(self._last_seq, 0.0, 0.0, self._f_stale | self._pending))
        self._pending = 0
        c.failsafe_commands += 1
        self._stale_at = now_ns + self._stale_ns  # keep commanding zero at the stale period

    def _send_heartbeat(self) -> None:
        c = self.counters
        data = self.heartbeat_codec.encode_raw({
            "seq": self._hb_seq & 0xFF, "node_state": _NODE_STATE[self._e2e],
            "backend": HEARTBEAT_CODES.get(self.backend.name, 255),
            "fault_count": min(c.crc_failed + c.wrong_format + c.seq_gaps + c.malformed + c.backend_faults,
                               0xFFFF),
            "late_count": min(c.late, 0xFFFF),
        })
        self._send(self.heartbeat_codec.frame_id, data)
        self._hb_seq += 1
        c.heartbeats += 1

    def _send(self, frame_id: int, data: bytes | bytearray) -> None:
        self.bus.send(Frame(arbitration_id=frame_id, data=data, is_extended_id=False))


def unwrap(value: int, ref: int, modulus: int) -> int:
    """The counter congruent to `value` modulo `modulus` nearest to `ref` (the lower one on a tie)."""
    half = modulus >> 1
    return ref + (value - ref + half) % modulus - half
