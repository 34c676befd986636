"""``fake-daq``: a simulated testbed behind the UDP DAQ protocol (plain Python, no ROS).

The building is the ``structure_sim`` simulation core (:class:`~structure_sim.simulation.StructureSimulator`, exact
ZOH force / FOH ground) under the ground motions of :mod:`structure_sim.ground_motion`, or with
``--evaluation-model FILE|NAME`` the exact sampled plant of that evaluation model
(:class:`~structure_sim.evaluation_plant.EvaluationPlant`: its building, sensors, actuators, delay and table;
docs/evaluation_model.md), the frames unchanged; the record and summary files then say which one ran
(``hybrid_common.contract.PLANT_EVALUATION_KEY``).  Per sample ``k``
(``t_k = k dt`` on the DAQ clock) it sends one sensor frame (measured signals, ``a_g(t_k)`` and the true response,
scaled to raw DAQ units by the channel map), then applies the actuator frames received over ``[t_k, t_{k+1})``
(story forces held, ZOH, clipped to the actuators' physical range), through the same command watchdog as the
simulator (:class:`~structure_sim.watchdog.CommandWatchdog`): a frame is a command only if its ``ref_seq``
answers one of the last ``max(64, timeout)`` samples (older: counted stale, not applied; ``NO_REF``: "no
command", nothing applied); with no new command for ``--command-timeout`` the force ramps to zero over
``--ramp-time`` and stays zero until commands resume -- the DAQ never holds a force when the bridge goes silent.
Frames from any address but the bridge's (``--bridge-host`` : ``--bridge-port``) are dropped (counted), and so are
frames of any link id but the first bridge's (``foreign_link``: a process that took over the bridge's port after
it died is not obeyed; restart the DAQ for a new bridge).  Its own link id is chosen at start.  ``--key-file``: the
link's shared key (HMAC-SHA256 over every datagram, docs/daq_protocol.md): its frames carry the tag, actuator
frames without the right one are dropped (counted).

* Real-time mode (default): one sample every ``dt / real_time_factor`` wall seconds.
* ``--lockstep``: integrate ``[t_k, t_{k+1})`` only once the actuator frame answering sensor frame ``k``
  (``ref_seq == seq_k``) arrived, or after ``--lockstep-timeout`` wall seconds (counted; the held force stays
  until the watchdog times out).  Frame 0 waits up to ``--start-timeout`` instead (the start handshake: the
  bridge publishes the first sample again until the controller's answer gets through discovery).
* ``--wait-for-bridge`` (default): the record starts at the first actuator frame received (the bridge sends a
  keep-alive frame once it has its subscribers), or after ``--wait-timeout`` (0 = wait forever).
* After the record the ground is at rest and the DAQ keeps streaming, unless ``--exit-on-end``.
* ``--pre-roll S``: the table at rest for ``S`` s before the ground motion starts (as a table waits for its
  operator; part of the record).  ``--offsets CHANNEL=VALUE`` (repeatable): a sensor offset added to the raw
  value of a sensor-frame channel (a signal name of the channel map or a channel index, raw DAQ units).
* Fault injection on sensor frames, seeded (``--fault-seed``): ``--drop``, ``--duplicate``, ``--reorder`` (sent
  after the next frame), ``--corrupt`` fractions; the last two frames of an ``--exit-on-end`` run are never
  faulted.  ``--stats-file`` gets a JSON summary (sequence numbers of every injected fault) at exit.
* ``--summary-file``: the plant summary JSON (``hybrid_common.contract.PLANT_SUMMARY_KEYS`` with ``realtime``),
  ``--record-file``: the full-rate record ``.npz`` (``PLANT_RECORD_FIELDS``), both written atomically at the end of
  the record and at exit.

Loopback only: ``--host`` and ``--bridge-host`` must be loopback addresses.  Exit code 0 at the end of the record
or on SIGINT/SIGTERM (the summary and files are written; a signal during that shutdown changes nothing), 130/143
(``ExitCode.SIGINT``/``SIGTERM``) on a signal before the DAQ started, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import select
import signal
import socket
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from hybrid_common.actuation import ActuationError, ActuatorMap
from hybrid_common.atomic_files import write_json_atomically
from hybrid_common.constants import DEFAULT_BRIDGE_PORT, DEFAULT_DAQ_PORT, DEFAULT_MODEL, DEFAULT_SAMPLE_RATE_HZ, G_STD
from hybrid_common.contract import PLANT_EVALUATION_KEY
from hybrid_common.errors import ExitCode
from hybrid_common.evaluation_model import load_evaluation_model
from hybrid_common.model import ModelError, load_model

from .daq_channels import ChannelMapError, load_channel_map
from .daq_codec import ACTUATOR_FRAME, NO_REF, SENSOR_FRAME, SEQ_MOD, encode, load_key, new_link_id
from .daq_network import is_loopback
from .daq_receiver import Receiver
from .evaluation_plant import make_plant, plant_description
from .ground_motion import GroundMotionError, make_ground_motion
from .parameters import KT_DEFAULTS
from .plant_record import PlantRecord, ignore_stop_signals, realtime_summary
from .watchdog import CommandWatchdog


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="fake-daq", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=DEFAULT_MODEL, help="built-in model name or model file")
    ap.add_argument("--p", action="append", default=[], metavar="DEVICE=VALUE",
                    help="passive device value, e.g. story_2.stiffness=1e5 (repeatable; default 0)")
    ap.add_argument("--sample-rate", type=float, default=DEFAULT_SAMPLE_RATE_HZ, help="Hz (0 = the default 500 Hz)")
    ap.add_argument("--ground-motion", default="el_centro", help="record name, kanai_tajimi, sine, file or none")
    ap.add_argument("--component", default="hor1")
    ap.add_argument("--ground-motion-file", default="")
    ap.add_argument("--file-units", default="m/s^2")
    ap.add_argument("--pga", type=float, default=0.0, help="model units; 0 = keep the record's amplitude")
    ap.add_argument("--pga-g", type=float, default=0.0, help="SI models only, in g")
    ap.add_argument("--time-scale", type=float, default=1.0)
    ap.add_argument("--duration", type=float, default=0.0, help="s; 0 = whole record (20 s for synthetic)")
    ap.add_argument("--seed", type=int, default=0, help="ground-motion and sensor-noise seed")
    ap.add_argument("--evaluation-model", default="", metavar="FILE|NAME",
                    help="run the plant of this evaluation model (built-in name or YAML file, "
                         "docs/evaluation_model.md) instead of the design model; '' = the design model")
    ap.add_argument("--sine-amplitude", type=float, default=1.0)
    ap.add_argument("--sine-frequency", type=float, default=1.0, help="Hz")
    ap.add_argument("--kt-omega-g", type=float, default=None)
    ap.add_argument("--kt-zeta-g", type=float, default=None)
    ap.add_argument("--kt-intensity", type=float, default=None)
    ap.add_argument("--excitation-band", type=float, nargs=2, default=(0.5, 20.0), metavar=("LOW", "HIGH"),
                    help="Hz: band of an identification excitation (white_noise, chirp, sine_sweep)")
    ap.add_argument("--excitation-rms", type=float, default=0.5, help="RMS of an identification excitation")
    ap.add_argument("--channel-map", default="", help="YAML channel map (default: derived from the model)")
    ap.add_argument("--no-response", action="store_true", help="default map without the true-response channels")
    ap.add_argument("--host", default="127.0.0.1", help="loopback address to listen on")
    ap.add_argument("--port", type=int, default=DEFAULT_DAQ_PORT, help="UDP port for actuator frames")
    ap.add_argument("--bridge-host", default="127.0.0.1", help="loopback address of the bridge")
    ap.add_argument("--bridge-port", type=int, default=DEFAULT_BRIDGE_PORT, help="UDP port for sensor frames")
    ap.add_argument("--key-file", default="", metavar="FILE",
                    help="the link's shared key (16-1024 bytes): every datagram authenticated with HMAC-SHA256")
    ap.add_argument("--real-time-factor", type=float, default=1.0)
    ap.add_argument("--spin-us", type=float, default=200.0,
                    help="us before each sample time spent polling instead of sleeping (a wake-up from sleep comes "
                         "50-250 us late here; a DAQ's hardware clock does not), 0-1000 (0 = sleep to the tick)")
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--lockstep-timeout", type=float, default=1.0, help="wall s")
    ap.add_argument("--start-timeout", type=float, default=10.0,
                    help="lock-step: wall s frame 0 waits for its answer (the start handshake), then a lock-step "
                         "timeout")
    ap.add_argument("--wait-for-bridge", dest="wait_for_bridge", action="store_true", default=True)
    ap.add_argument("--no-wait-for-bridge", dest="wait_for_bridge", action="store_false")
    ap.add_argument("--wait-timeout", type=float, default=0.0, help="wall s; 0 = forever")
    ap.add_argument("--exit-on-end", action="store_true")
    for name in ("drop", "duplicate", "reorder", "corrupt"):
        ap.add_argument(f"--{name}", type=float, default=0.0, help=f"fraction of sensor frames to {name}")
    ap.add_argument("--fault-seed", type=int, default=0)
    ap.add_argument("--stats-file", default="", help="JSON summary with the injected faults' sequence numbers")
    ap.add_argument("--summary-file", default="", help="plant summary JSON (hybrid_common.contract."
                    "PLANT_SUMMARY_KEYS), written atomically at the end of the record and at exit")
    ap.add_argument("--record-file", default="", help="full-rate record .npz (hybrid_common.contract."
                    "PLANT_RECORD_FIELDS), written at the end of the record and at exit")
    ap.add_argument("--command-timeout", type=float, default=0.0,
                    help="s; no accepted command for this long -> zero force (0 = max(3 sample periods, 0.1 s))")
    ap.add_argument("--ramp-time", type=float, default=0.0, help="s; ramp to zero force once timed out (0 = step)")
    ap.add_argument("--pre-roll", type=float, default=0.0, metavar="S",
                    help="s at rest before the ground motion starts (part of the record), 0-3600")
    ap.add_argument("--offsets", action="append", default=[], metavar="CHANNEL=VALUE",
                    help="sensor offset added to a sensor-frame channel's raw value (CHANNEL: a signal name of the "
                         "channel map or a channel index; raw DAQ units; repeatable)")
    return ap


def sensor_offsets(items: list[str], cmap: Any) -> np.ndarray:
    """The raw offset of every sensor-frame channel from ``--offsets CHANNEL=VALUE`` items (0 where none)."""
    out = np.zeros(cmap.n_sensor)
    by_name = {c.signal: c.channel for c in cmap.sensors}
    for item in items:
        name, _, value = item.partition("=")
        name = name.strip()
        try:
            v = float(value)
            ch = by_name[name] if name in by_name else int(name)
        except (ValueError, KeyError):
            raise ValueError(f"--offsets {item!r}: expected CHANNEL=VALUE with CHANNEL a signal of the channel map "
                             f"({', '.join(by_name)}) or a channel index, VALUE a number") from None
        if not (0 <= ch < cmap.n_sensor and math.isfinite(v)):
            raise ValueError(f"--offsets {item!r}: channel in [0, {cmap.n_sensor}) and a finite value")
        out[ch] += v
    return out


class FakeDaq:
    """The simulated DAQ (see module docstring).  Construct from parsed arguments, then :meth:`run`."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        for h in (args.host, args.bridge_host):
            if not is_loopback(h):
                raise ValueError(f"host {h!r}: the fake DAQ talks to loopback addresses only")
        rate = args.sample_rate if args.sample_rate != 0 else DEFAULT_SAMPLE_RATE_HZ
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"--sample-rate: must be > 0 Hz, got {rate}")
        for name in ("drop", "duplicate", "reorder", "corrupt"):
            v = getattr(args, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"--{name}: a fraction in [0, 1], got {v}")
        if args.drop + args.duplicate + args.reorder + args.corrupt > 1.0:
            raise ValueError("--drop + --duplicate + --reorder + --corrupt must be <= 1")
        if not (args.lockstep_timeout > 0 and args.real_time_factor > 0 and args.start_timeout > 0):
            raise ValueError("--lockstep-timeout, --start-timeout and --real-time-factor must be > 0")
        if not 0.0 <= args.spin_us <= 1000.0:
            raise ValueError(f"--spin-us: must be in [0, 1000] us, got {args.spin_us}")
        if not 0.0 <= args.command_timeout <= 1.0 or not 0.0 <= args.ramp_time <= 1.0:
            raise ValueError("--command-timeout, --ramp-time: must be in [0, 1] s")
        self.dt = 1.0 / rate
        self.watchdog = CommandWatchdog(self.dt, args.command_timeout, args.ramp_time)
        self.model = load_model(args.model)
        p = {}
        for item in args.p:
            name, _, value = item.partition("=")
            try:
                p[name.strip()] = float(value)
            except ValueError:
                raise ValueError(f"--p {item!r}: expected DEVICE=VALUE") from None
        evaluation = load_evaluation_model(args.evaluation_model) if args.evaluation_model else None
        self.sim = make_plant(self.model, self.dt, self.model.p_from_dict(p), evaluation, seed=args.seed)
        if not (math.isfinite(args.pre_roll) and 0.0 <= args.pre_roll <= 3600.0):
            raise ValueError(f"--pre-roll: must be in [0, 3600] s, got {args.pre_roll}")
        self.ag = np.concatenate([np.zeros(round(args.pre_roll / self.dt)), self._ground_motion()])
        self.cmap = load_channel_map(args.channel_map, self.model, with_response=not args.no_response)
        self.offsets = sensor_offsets(args.offsets, self.cmap)
        try:
            self.actuators: ActuatorMap | None = ActuatorMap(self.model)
        except ActuationError:
            self.actuators = None
        n_act = len(self.model.actuators)
        self.story_forces = np.zeros(n_act)  # held command (N)
        self.command_index = -1  # the sensor sample the held command answers (-1: none)
        self.received_k: int | None = None  # the sample during which the last accepted command arrived
        self.applied = np.zeros(n_act)  # story forces applied over the last integrated sample
        self.commands = {"accepted": 0, "stale": 0, "no_command": 0}
        self.foreign = 0
        self.record = PlantRecord(self.ag.size, self.model.n_floors, n_act, plant_description(self.sim))
        self._run_t0 = self._run_cpu0 = 0.0
        self._run_wall: float | None = None
        self._run_cpu: float | None = None
        self.key = load_key(args.key_file, "--key-file") if args.key_file else None
        self.link = new_link_id()
        # bound to the first bridge's link: a process that takes the bridge's port later is not obeyed
        self.receiver = Receiver(ACTUATOR_FRAME, self.cmap.n_actuator, key=self.key, accept_new_links=False)
        self.rng = np.random.default_rng([int(args.fault_seed), 7])
        self.faults: dict[str, list[int]] = {"dropped": [], "duplicated": [], "reordered": [], "corrupted": []}
        self._pending: tuple[int, bytes] | None = None
        self.sent = 0
        self.clipped = 0
        self.lockstep_timeouts = 0
        self.overruns = 0
        self.k = 0
        self._answered = -1
        # timing of every sample (monotonic s, NaN = none): when its sample was due, when its frame went out and when
        # the actuator frame answering it came back (the DAQ-side round trip, :func:`timing_summary`)
        self.due_at = np.full(self.ag.size + 2, np.nan)
        self.sent_at = np.full(self.ag.size + 2, np.nan)
        self.answered_at = np.full(self.ag.size + 2, np.nan)
        self.stop = False
        self.sock = socket.socket(socket.AF_INET6 if ":" in args.host else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((args.host, args.port))
        self.sock.setblocking(False)
        self.dest = (args.bridge_host, args.bridge_port)
        self.bridge_source = (str(socket.getaddrinfo(args.bridge_host, args.bridge_port, type=socket.SOCK_DGRAM)
                                  [0][4][0]), int(args.bridge_port))

    def _ground_motion(self) -> np.ndarray:
        a = self.args
        gf = self.model.ground_filter
        pga = a.pga
        if a.pga_g > 0:
            if self.model.units != "SI":
                raise ValueError("--pga-g: only for SI models")
            pga = a.pga_g * G_STD
        _gm, a_k = make_ground_motion(
            a.ground_motion, dt=self.dt, duration=a.duration, pga=pga if pga > 0 else None,
            time_scale=a.time_scale, component=a.component, seed=a.seed, path=a.ground_motion_file,
            file_units=a.file_units, sine_amplitude=a.sine_amplitude, sine_frequency=a.sine_frequency,
            kt_omega_g=a.kt_omega_g if a.kt_omega_g is not None else (gf.omega_g if gf else KT_DEFAULTS[0]),
            kt_zeta_g=a.kt_zeta_g if a.kt_zeta_g is not None else (gf.zeta_g if gf else KT_DEFAULTS[1]),
            kt_intensity=a.kt_intensity if a.kt_intensity is not None else (gf.intensity if gf else KT_DEFAULTS[2]),
            excitation_band=tuple(a.excitation_band), excitation_rms=a.excitation_rms)
        return a_k

    # -- receive ---------------------------------------------------------------------------------
    def _drain(self) -> bool:
        """Read all pending actuator frames; True if at least one valid frame arrived."""
        got = False
        while True:
            try:
                data, source = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return got
            except OSError:  # e.g. ICMP port unreachable reported on a connected-less socket
                continue
            if (source[0], source[1]) != self.bridge_source:
                self.foreign += 1
                continue
            frame = self.receiver.feed(data)
            if frame is None:
                continue
            got = True
            if frame.ref_seq == NO_REF:  # "no command": the link is alive, nothing to apply
                self.commands["no_command"] += 1
                continue
            age = (self.k - frame.ref_seq) % SEQ_MOD
            if not self.watchdog.accepts(age):  # answers no sample of the watchdog's window
                self.commands["stale"] += 1
                continue
            s = self.cmap.actuators_from_raw(frame.values)
            if self.actuators is not None:
                s, clipped = self.actuators.clip_physical(s)
                self.clipped += bool(clipped.any())
                self.story_forces = s
                self.command_index = self.k - age
                self.received_k = self.k
                self.commands["accepted"] += 1
            if age == 0:
                self._answered = self.k
                if self.k < self.answered_at.size:
                    self.answered_at[self.k] = time.monotonic()

    def _wait(self, until: float, stop_when_answered: bool = False) -> bool:
        """Process actuator frames until the wall time ``until`` (monotonic); True if answered first.  The last
        ``--spin-us`` before ``until`` poll the socket instead of sleeping, so the tick is kept to the microsecond
        (free-running)."""
        spin = 0.0 if self.args.lockstep else self.args.spin_us * 1e-6
        while not self.stop:
            if stop_when_answered and self._answered == self.k:
                return True
            left = until - time.monotonic()
            if left <= 0:
                return False
            if left <= spin:
                self._drain()
                continue
            try:
                ready, _, _ = select.select([self.sock], [], [], min(left - spin, 0.05))
            except InterruptedError:
                continue
            if ready:
                self._drain()
        return False

    # -- send ------------------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        if self.k < self.sent_at.size and math.isnan(self.sent_at[self.k]):  # the first send of sample k
            self.sent_at[self.k] = time.monotonic()
        try:
            self.sock.sendto(data, self.dest)
        except OSError:
            pass  # nobody listening yet: a DAQ streams regardless
        self.sent += 1

    def _corrupt(self, data: bytes) -> bytes:
        kind = int(self.rng.integers(4))
        if kind == 0:  # flip one byte
            b = bytearray(data)
            b[int(self.rng.integers(len(b)))] ^= int(self.rng.integers(1, 256))
            return bytes(b)
        if kind == 1:  # truncated
            return data[:int(self.rng.integers(len(data)))]
        if kind == 2:  # one byte too many
            return data + bytes([int(self.rng.integers(256))])
        return self.rng.bytes(int(self.rng.integers(0, 2 * len(data))))  # garbage

    def send_sensor_frame(self, protect: bool = False) -> None:
        seq = self.k % SEQ_MOD
        y = self.sim.measure()
        ag = float(self.ag[self.k]) if self.k < self.ag.size else 0.0
        f = self._floor_forces(self.applied)  # what an accelerometer reads at t_k: the force held before
        r = self.sim.response(f)
        raw = self.cmap.sensors_to_raw(y, ag, r.q, r.qdot, r.abs_acc) + self.offsets
        data = encode(SENSOR_FRAME, seq, self.k * self.dt, raw, link=self.link, key=self.key)
        if self._pending is not None:  # a held-back frame goes out after this one
            self._send(data)
            self._send(self._pending[1])
            self.faults["reordered"].append(self._pending[0])
            self._pending = None
            return
        a = self.args
        u = float(self.rng.random()) if not protect else 2.0
        if u < a.drop:
            self.faults["dropped"].append(seq)
        elif u < a.drop + a.duplicate:
            self._send(data)
            self._send(data)
            self.faults["duplicated"].append(seq)
        elif u < a.drop + a.duplicate + a.reorder:
            self._pending = (seq, data)
        elif u < a.drop + a.duplicate + a.reorder + a.corrupt:
            self._send(self._corrupt(data))
            self.faults["corrupted"].append(seq)
        else:
            self._send(data)

    def _floor_forces(self, story_forces: np.ndarray) -> np.ndarray:
        if self.actuators is None:
            return np.zeros(self.model.n_floors)
        return self.actuators.floor_forces(story_forces)

    def _apply(self) -> tuple[np.ndarray, int]:
        """The floor forces over ``[t_k, t_k+1)`` (the held command through the watchdog) and the index of the
        command they come from (-1: none)."""
        ci = self.command_index
        factor = self.watchdog.factor(None if self.received_k is None else self.k - self.received_k)
        np.multiply(self.story_forces, factor, out=self.applied)
        if factor == 0.0:
            ci = -1
        return self._floor_forces(self.applied), ci

    def _record_row(self, k: int, x_k: np.ndarray, f: np.ndarray, applied: np.ndarray, ci: int) -> None:
        """Row ``k`` of the record: the response at state ``x_k`` under floor forces ``f`` (story forces
        ``applied``, from command ``ci``); written once the next frame is out (bookkeeping, off the deadline)."""
        if k < self.record.capacity:
            r = self.sim.response(f, x=x_k)
            self.record.add(k, k * self.dt, r.q, r.qdot, r.abs_acc, float(self.ag[k]), applied, ci)
            if k == self.record.capacity - 1:
                self._end_record()

    def _end_record(self) -> None:
        self._run_wall = time.monotonic() - self._run_t0
        self._run_cpu = time.process_time() - self._run_cpu0
        self.write_files()

    def write_files(self) -> None:
        """The summary and record files (when asked for)."""
        if self.args.record_file:
            self.record.save(self.args.record_file)
        if self.args.summary_file:
            write_json_atomically(self.args.summary_file, self.summary(), sort_keys=True)

    # -- run -------------------------------------------------------------------------------------
    def run(self) -> None:
        a = self.args
        if a.wait_for_bridge:
            end = time.monotonic() + (a.wait_timeout if a.wait_timeout > 0 else math.inf)
            while not self.stop and time.monotonic() < end and self.receiver.counters.accepted == 0:
                self._wait(min(end, time.monotonic() + 0.1))
        n = self.ag.size
        period = self.dt / a.real_time_factor
        t0 = time.monotonic()
        self._run_t0, self._run_cpu0 = t0, time.process_time()
        row: tuple[int, np.ndarray, np.ndarray, np.ndarray, int] | None = None  # the record row not yet written
        while not self.stop:
            if a.exit_on_end and self.k >= n:
                break
            if self.k < self.due_at.size:
                self.due_at[self.k] = t0 + self.k * period
            self.send_sensor_frame(protect=a.exit_on_end and self.k >= n - 2)
            if row is not None:  # the previous sample's row, now that this sample's frame is out
                self._record_row(*row)
            if a.lockstep:
                wait = a.start_timeout if self.k == 0 else a.lockstep_timeout  # frame 0: the start handshake
                if not self._wait(time.monotonic() + wait, stop_when_answered=True) and not self.stop:
                    self.lockstep_timeouts += 1
            else:
                nxt = t0 + (self.k + 1) * period
                if time.monotonic() > nxt + 5 * period:  # far behind (e.g. the process was stopped): resync
                    self.overruns += 1
                    t0 = time.monotonic() - (self.k + 1) * period
                    nxt = t0 + (self.k + 1) * period
                self._wait(nxt)
            ag0 = float(self.ag[self.k]) if self.k < n else 0.0
            ag1 = float(self.ag[self.k + 1]) if self.k + 1 < n else 0.0
            f, ci = self._apply()
            row = (self.k, self.sim.x, f, self.applied.copy(), ci)  # step() makes a new state array: x_k stays
            self.sim.step(f, ag0, ag1)
            self.k += 1
        if row is not None:
            self._record_row(*row)
        if self._pending is not None:
            self._send(self._pending[1])
            self.faults["reordered"].append(self._pending[0])
            self._pending = None

    def summary(self) -> dict[str, Any]:
        """Counters, the injected faults and the plant summary keys (``hybrid_common.contract``)."""
        rows = self.record.rows
        started = self._run_t0 > 0
        wall = self._run_wall if self._run_wall is not None else (time.monotonic() - self._run_t0 if started else 0.0)
        cpu = self._run_cpu if self._run_cpu is not None else (
            time.process_time() - self._run_cpu0 if started else 0.0)
        return {"node": "fake_daq", "link": {"id": self.link, "bridge": self.receiver.link,
                                             "authenticated": self.key is not None},
                "samples": max(self.k, rows), "record_samples": int(self.ag.size),
                "complete": rows == self.record.capacity, "sent": self.sent, "faults": self.faults,
                "fault_counts": {k: len(v) for k, v in self.faults.items()},
                "lockstep_timeouts": self.lockstep_timeouts, "overruns": self.overruns, "clipped": self.clipped,
                "actuator_frames": {**self.receiver.counters.as_dict(), "foreign": self.foreign},
                "commands": {**self.commands, "clipped": self.clipped},
                "watchdog": {**self.watchdog.counters.as_dict(), "timeout_samples": self.watchdog.timeout_samples,
                             "ramp_time": self.watchdog.ramp_time},
                "realtime": realtime_summary(self.record.command_index[:rows], self.dt, wall, cpu,
                                             self.watchdog.counters.episodes),
                "timing": timing_summary(self.due_at[:rows], self.sent_at[:rows], self.answered_at[:rows]),
                "record_file": self.args.record_file, "sample_rate": 1.0 / self.dt,
                **({} if self.record.evaluation is None else {PLANT_EVALUATION_KEY: self.record.evaluation})}

    def close(self) -> None:
        self.sock.close()


def timing_summary(due_at: np.ndarray, sent_at: np.ndarray, answered_at: np.ndarray) -> dict[str, Any]:
    """The DAQ-side timing of a run (monotonic s in, us out): ``send_delay_us`` (frame sent - sample due; the DAQ's
    own lateness, free-running only) and ``round_trip_us`` (answering actuator frame received - sensor frame sent),
    each ``{p50, p99, p999, max, samples}``; ``unanswered`` = samples sent whose answer never came back."""
    def stats(x: np.ndarray) -> dict[str, float | int | None]:
        x = x[np.isfinite(x)] * 1e6
        if x.size == 0:
            return {"p50": None, "p99": None, "p999": None, "max": None, "samples": 0}
        q = np.percentile(x, [50, 99, 99.9])
        return {"p50": float(q[0]), "p99": float(q[1]), "p999": float(q[2]), "max": float(x.max()),
                "samples": int(x.size)}

    sent = np.isfinite(sent_at)
    return {"send_delay_us": stats(sent_at - due_at), "round_trip_us": stats(answered_at - sent_at),
            "unanswered": int(np.sum(sent & ~np.isfinite(answered_at)))}


class _StopSignals:
    """SIGINT/SIGTERM from the start of :func:`main` to its return: the first one is remembered and every one tells
    the running DAQ (once there is one) to stop; none raises, so a signal during the shutdown cannot cut it short."""

    def __init__(self) -> None:
        self.first: int | None = None
        self.daq: FakeDaq | None = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self)

    def __call__(self, sig: int, _frame: Any) -> None:
        if self.first is None:
            self.first = sig
        if self.daq is not None:
            self.daq.stop = True

    def attach(self, daq: FakeDaq) -> None:
        """From now on a signal stops ``daq`` (at once, if one came already)."""
        self.daq = daq
        daq.stop = daq.stop or self.first is not None


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``fake-daq``: 0 after the run (also one ended by SIGINT/SIGTERM, however late the signal),
    ``ExitCode.SIGINT``/``SIGTERM`` when a signal came before the DAQ started, 2 on bad arguments."""
    stops = _StopSignals()
    try:
        args = build_parser().parse_args(argv)
        try:
            daq = FakeDaq(args)
        except (ValueError, ModelError, GroundMotionError, ChannelMapError, OSError) as exc:
            print(f"fake_daq: {exc}", file=sys.stderr)
            return ExitCode.INVALID_INPUT
        if stops.first is not None:  # interrupted while starting: nothing ran, nothing to write
            daq.close()
            return ExitCode.SIGTERM if stops.first == signal.SIGTERM else ExitCode.SIGINT
        stops.attach(daq)
        ran = f" as evaluation model {daq.record.evaluation['evaluation_model']}" if daq.record.evaluation else ""
        print(f"fake_daq: model {daq.model.name}{ran}, {daq.ag.size} samples at {1.0 / daq.dt:g} Hz, sensor "
              f"frames of {daq.cmap.n_sensor} channels to {daq.dest[0]}:{daq.dest[1]}, actuator frames on "
              f"{args.host}:{args.port}{', lockstep' if args.lockstep else ''}", flush=True)
        gc.freeze()  # start-up objects out of the collector's reach: no multi-ms full collections mid-run
        try:
            daq.run()
        finally:
            daq.close()
            summary = daq.summary()
            print("fake_daq summary: " + json.dumps({k: v for k, v in summary.items() if k != "faults"}),
                  flush=True)
            if args.stats_file:
                Path(args.stats_file).write_text(json.dumps(summary))
            try:
                daq.write_files()
            except OSError as exc:
                print(f"fake_daq: cannot write the summary/record file: {exc}", file=sys.stderr)
        return ExitCode.OK
    finally:
        # the interpreter restores the default action of Python-level handlers in its teardown: a signal then
        # would kill the process (exit -2/-15) after a clean run
        ignore_stop_signals()


if __name__ == "__main__":
    sys.exit(main())
