"""The identification schedule on the bus: the service times it, the speaker nodes play it.

With ``[identification] speakers = "bus"`` in unknown-signal mode, ``teach`` and ``run`` wait
for every speaker node's liveliness token ``<ns>/alive/speaker/<k>`` (``aural-servo
speaker``), then publish an ``IdentificationSchedule`` on ``<ns>/identification/schedule``
(JSON, schema ``aural_servo.identification_schedule``; also answered to queries, for a node
that starts or reconnects later): the wall-clock UNIX time [ns] of its start, ``SCHEDULE_LEAD_S``
in the future, the slot length and lead-in gap of ``[identification]``, the order of the solo
slots and the start of the joint part, under a fresh id. Source ``order[p]`` plays alone in
``[start + p slot + gap, start + (p + 1) slot)``, every source from ``joint_start`` on; a
schedule with no slots (identities from the home file) is the joint part from its start.

The service then identifies against it: ``SampleClock`` maps wall-clock time onto the capture's
sample clock and ``ScheduledStart`` hands on the capture from the schedule's start sample, so
that the identification phases (``tracking.phases``, which count from the first sample) line
up with the slots. The mapping's error is the speakers' output latency left uncompensated plus
the capture latency misestimated (``tests/beacons/test_speaker.py`` measures it end to end on a
PulseAudio device); the first half of each slot, which settles and is not used to identify,
absorbs it.
"""

from __future__ import annotations

import json
import logging
import secrets
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Self

import zenoh

from service.bus import BusConfig, declare_liveliness, key_layout
from service.errors import BusError, SourceError
from service.messages import AudioBlock

if TYPE_CHECKING:  # a speaker node imports this module: not the service's heavy floors
    from service.config import ServiceConfig
    from service.sources import FrameSource, SourceStats

log = logging.getLogger("aural_servo.schedule")

SCHEMA = "aural_servo.identification_schedule"
# the start is this far in the future when published [s]: the put reaches the nodes in
# milliseconds and their streams are already open (they play silence while they wait); the
# rest lets the capture's clock be measured on blocks read before the start
SCHEDULE_LEAD_S = 1.0
POLL_S = 0.1  # a wait for the speakers looks at its stop event this often [s]
# the capture may reach a schedule's start this much late (or its slots' lead-in gap, if
# longer) [s]: the end of each slot's identified half then spills into the next slot's silence
# or settling, as the schedule's timing error does (tens of ms, tests/beacons/test_speaker.py)
MAX_LATE_S = 0.05
QUERY_TIMEOUT_S = 1.0  # longest wait for another service's answer to a query [s]


def schedule_key(bus: BusConfig) -> str:
    """``<ns>/identification/schedule``."""
    return "/".join(c for c in (key_layout(bus).namespace, "identification", "schedule") if c)


@dataclass(frozen=True)
class IdentificationSchedule:
    """One identification run in wall-clock time.

    schedule_id : hex, new for every run. start_ns : UNIX time of the first slot [ns].
    slot_s / gap_s : slot length and the silent lead-in of each slot [s].
    order : 1-based source indexes, one solo slot each, in this order (empty: no solo slots).
    joint_start_ns : UNIX time from which every source plays [ns]
    (start_ns + len(order) * slot_s).
    """

    schedule_id: str
    start_ns: int
    slot_s: float
    gap_s: float
    order: tuple[int, ...]
    joint_start_ns: int

    @classmethod
    def starting(cls, start_ns: int, slot_s: float, gap_s: float, order: tuple[int, ...]
                 ) -> IdentificationSchedule:
        """A new schedule (fresh id) of ``order``'s slots from ``start_ns``."""
        joint = start_ns + round(len(order) * slot_s * 1e9)
        return cls(secrets.token_hex(8), start_ns, slot_s, gap_s, order, joint)

    def on_intervals(self, index: int, sample_rate: int) -> tuple[tuple[int, int | None], ...]:
        """When source ``index`` (1-based) plays, as [a, b) schedule samples at
        ``sample_rate`` [Hz] counted from ``start_ns`` (b None: for ever): its solo slot
        after the gap, if it has one, then the joint part."""
        def sample(t_ns: int) -> int:
            return round((t_ns - self.start_ns) * sample_rate / 1e9)

        slot_ns = round(self.slot_s * 1e9)
        solo = [(sample(self.start_ns + p * slot_ns + round(self.gap_s * 1e9)),
                 sample(self.start_ns + (p + 1) * slot_ns))
                for p, k in enumerate(self.order) if k == index]
        return (*solo, (sample(self.joint_start_ns), None))

    def to_json(self) -> bytes:
        """The payload published on ``schedule_key`` (JSON, schema ``SCHEMA``)."""
        return json.dumps({
            "schema": SCHEMA, "id": self.schedule_id, "start_unix_ns": self.start_ns,
            "slot_s": self.slot_s, "gap_s": self.gap_s, "order": list(self.order),
            "joint_start_unix_ns": self.joint_start_ns,
        }).encode()

    @classmethod
    def from_json(cls, payload: bytes) -> IdentificationSchedule:
        """Inverse of ``to_json``; BusError (one line) for anything else."""
        try:
            data = json.loads(payload)
            if data["schema"] != SCHEMA:
                raise ValueError(f"schema {data['schema']!r}")
            schedule = cls(str(data["id"]), int(data["start_unix_ns"]),
                           float(data["slot_s"]), float(data["gap_s"]),
                           tuple(int(k) for k in data["order"]),
                           int(data["joint_start_unix_ns"]))
            schedule.check()
        except (ValueError, KeyError, TypeError, OverflowError) as exc:
            raise BusError(f"malformed identification schedule: {exc}") from None
        return schedule

    def check(self) -> None:
        """ValueError (one line) unless the slots are finite, the gap inside them, the
        sources 1-based and the joint part where the slots end."""
        if not 0.0 < self.slot_s <= 3600.0:
            raise ValueError(f"slot_s {self.slot_s!r} not in (0, 3600]")
        if not 0.0 <= self.gap_s < self.slot_s:
            raise ValueError(f"gap_s {self.gap_s!r} not in [0, slot_s)")
        if any(k < 1 for k in self.order):
            raise ValueError(f"order {list(self.order)}: sources are 1-based")
        joint = self.start_ns + round(len(self.order) * self.slot_s * 1e9)
        if abs(self.joint_start_ns - joint) > 1_000:
            raise ValueError(f"joint_start_unix_ns {self.joint_start_ns} is not where the "
                             f"slots end ({joint})")


def monotonic_to_unix_ns() -> int:
    """time.time_ns() - time.monotonic_ns() now [ns]: add it to a monotonic time."""
    return time.time_ns() - time.monotonic_ns()


class SampleClock:
    """The capture's stream index <-> wall-clock UNIX time.

    A block's last sample was captured before its delivery, by however long the block
    waited to be read: each block gives an upper bound of the wall time of stream index 0,
    ``delivery - (first_sample + n_frames) / rate``, and the smallest seen (the block read the
    soonest) is the estimate. PortAudio's input latency is not taken off: it is the size of
    its buffer, while a callback hands each period on as soon as it is captured (taken off, it
    put the slots 40 ms late on a PulseAudio source). The source's clock is taken as exact (a
    sound card 100 ppm off drifts 0.1 ms per second: negligible over a schedule).
    """

    def __init__(self, sample_rate: int) -> None:
        self.sample_rate = sample_rate
        self.origin_ns: float | None = None  # UNIX time of stream index 0 [ns]

    def observe(self, block: AudioBlock, delivered_unix_ns: int) -> None:
        """Use ``block``, delivered at UNIX time ``delivered_unix_ns``."""
        end = block.first_sample + block.n_frames
        origin = delivered_unix_ns - end * 1e9 / self.sample_rate
        self.origin_ns = origin if self.origin_ns is None else min(self.origin_ns, origin)

    def sample_at(self, unix_ns: int) -> int:
        """Stream index captured at UNIX time ``unix_ns``."""
        if self.origin_ns is None:
            raise SourceError("no block observed yet: the capture's clock is unknown")
        return round((unix_ns - self.origin_ns) * self.sample_rate / 1e9)


class ScheduledStart:
    """``source`` from the sample captured at the schedule's start on (a FrameSource): blocks
    before it are read (to measure the clock, ``SampleClock``) and dropped, the one holding it
    is cut there. A capture first read after the start (its reader was busy past the
    schedule's lead) cannot place it: more than ``max_late_s`` [s] late is a SourceError,
    less is taken from the first block read."""

    def __init__(self, source: FrameSource, start_ns: int, max_late_s: float = MAX_LATE_S
                 ) -> None:
        self.source = source
        self.sample_rate = source.sample_rate
        self.block_size = source.block_size
        self.clock = SampleClock(source.sample_rate)
        self.start_ns = start_ns
        self.max_late_s = max_late_s
        self._start_sample: int | None = None  # stream index of start_ns, once reached
        self._to_unix_ns = monotonic_to_unix_ns()

    def read(self) -> AudioBlock | None:
        """The next block, from the schedule's start sample on."""
        while (block := self.source.read()) is not None:
            if self._start_sample is not None:
                return block
            self.clock.observe(block, round(block.wall_time * 1e9) + self._to_unix_ns)
            start = self.clock.sample_at(self.start_ns)
            if block.first_sample + block.n_frames <= start:
                continue
            cut = start - block.first_sample
            if -cut > self.max_late_s * self.sample_rate:
                raise SourceError(
                    f"the capture was first read {-cut / self.sample_rate * 1e3:.0f} ms after "
                    f"the identification schedule's start (at most {self.max_late_s * 1e3:.0f} "
                    "ms): its slots cannot be placed; the host was too busy, run again")
            cut = max(cut, 0)
            self._start_sample = block.first_sample + cut
            return AudioBlock(block.samples[cut:], self._start_sample, block.sample_rate,
                              block.wall_time)
        return None

    @property
    def stats(self) -> SourceStats:
        """The wrapped source's counters."""
        return self.source.stats

    def close(self) -> None:
        """Close the wrapped source."""
        self.source.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def wait_for_speakers(session: zenoh.Session, bus: BusConfig, count: int, timeout_s: float,
                      stop: threading.Event | None = None) -> bool:
    """Block until the liveliness tokens of speakers 1 .. ``count`` are all on the bus (True),
    or ``stop`` is set (False); BusError naming the missing ones after ``timeout_s`` [s]."""
    layout = key_layout(bus)
    wanted = {layout.speaker_alive(k): k for k in range(1, count + 1)}
    alive: set[str] = set()
    changed = threading.Condition()

    def on_token(sample: zenoh.Sample) -> None:
        with changed:
            key = str(sample.key_expr)
            if sample.kind == zenoh.SampleKind.PUT:
                alive.add(key)
            else:
                alive.discard(key)
            changed.notify_all()

    watcher = session.liveliness().declare_subscriber(f"{layout.alive_prefix}/speaker/*",
                                                      on_token, history=True)
    deadline = time.monotonic() + timeout_s
    try:
        with changed:
            while not wanted.keys() <= alive:
                if stop is not None and stop.is_set():
                    return False
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(k for key, k in wanted.items() if key not in alive)
                    who = (f"speaker {missing[0]} of {count} did not announce itself"
                           if len(missing) == 1 else f"speakers {', '.join(map(str, missing))} "
                           f"of {count} did not announce themselves")
                    raise BusError(
                        f"{who} in {timeout_s:g} s (liveliness "
                        f"{layout.alive_prefix}/speaker/<k>): start 'aural-servo speaker "
                        "--config C --index K' for each, on this bus"
                    )
                changed.wait(min(left, POLL_S))
    finally:
        watcher.undeclare()
    return True


class SchedulePublisher:
    """Publishes schedules on ``schedule_key`` and answers queries with the current one; on
    close, deletes it (the nodes fall silent) and undeclares."""

    def __init__(self, session: zenoh.Session, bus: BusConfig) -> None:
        self.key = schedule_key(bus)
        self._service_key = key_layout(bus).service_alive
        self._session = session
        self.current: IdentificationSchedule | None = None
        self._queryable = session.declare_queryable(self.key, self._answer)

    def _answer(self, query: zenoh.Query) -> None:
        current = self.current
        if current is not None:
            query.reply(self.key, current.to_json())

    def check_alone(self, timeout_s: float = QUERY_TIMEOUT_S) -> None:
        """BusError (one line) when another service is on the bus (its liveliness token, or
        its schedule answered for the key; before this one declares its token): the nodes
        would follow the latest of the two schedules, and fall silent when either ends."""
        for reply in self._session.liveliness().get(self._service_key, timeout=timeout_s):
            if reply.ok is not None:
                raise BusError(
                    f"another service is alive on this bus ({self._service_key}): one "
                    "service per [bus] namespace can time the speaker nodes")
        for reply in self._session.get(self.key, timeout=timeout_s):
            if reply.ok is not None:
                raise BusError(
                    f"another service's identification schedule is on {self.key}: one "
                    "service per [bus] namespace can time the speaker nodes")

    def publish(self, schedule: IdentificationSchedule) -> None:
        """Put ``schedule`` and answer queries with it from now on."""
        self.current = schedule
        self._session.put(self.key, schedule.to_json(), express=True,
                          encoding=zenoh.Encoding.APPLICATION_JSON)

    def close(self) -> None:
        """Withdraw the current schedule (a DELETE on the key) and undeclare."""
        if self.current is not None:
            self._session.delete(self.key)
            self.current = None
        self._queryable.undeclare()


class ScheduleFollower:
    """A speaker node's view of the service's schedule: ``on_change(schedule, published)`` is
    called (from Zenoh's threads) with each new schedule published (``published`` True: it
    left the service ``SCHEDULE_LEAD_S`` before its start, milliseconds ago) or answered to a
    query (False: it may be under way), and with None (False) when it is withdrawn or the
    service's liveliness token disappears (the service is gone: a schedule without it is
    never resumed)."""

    def __init__(self, session: zenoh.Session, bus: BusConfig,
                 on_change: Callable[[IdentificationSchedule | None, bool], None]) -> None:
        self.key = schedule_key(bus)
        self._session, self._on_change = session, on_change
        self._lock = threading.Lock()
        self.current: IdentificationSchedule | None = None
        self._schedules = session.declare_subscriber(self.key, self._on_sample)
        self._service = session.liveliness().declare_subscriber(
            key_layout(bus).service_alive, self._on_service, history=True)

    def query(self) -> None:
        """Ask the service for its current schedule (the answer arrives as a publication)."""
        self._session.get(self.key, self._on_reply)

    def _on_reply(self, reply: zenoh.Reply) -> None:
        if reply.ok is not None:
            self._on_sample(reply.ok, published=False)

    def _on_sample(self, sample: zenoh.Sample, published: bool = True) -> None:
        schedule = None
        if sample.kind == zenoh.SampleKind.PUT:
            try:
                schedule = IdentificationSchedule.from_json(sample.payload.to_bytes())
            except BusError as exc:
                log.warning("%s: ignored", exc)
                return
        self._set(schedule, published and schedule is not None)

    def _on_service(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self._set(None, False)
        else:
            self.query()

    def _set(self, schedule: IdentificationSchedule | None, published: bool) -> None:
        with self._lock:
            same = (schedule is None if self.current is None else
                    schedule is not None and schedule.schedule_id == self.current.schedule_id)
            if same:
                return
            self.current = schedule
            self._on_change(schedule, published)

    def close(self) -> None:
        """Undeclare the subscriptions."""
        self._schedules.undeclare()
        self._service.undeclare()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def speakers_on_the_bus(config: ServiceConfig) -> bool:
    """True when the speaker nodes play the identification schedule the service publishes:
    ``identification.speakers = "bus"`` in unknown-signal mode (beacons need no schedule)."""
    return config.identification.speakers == "bus" and not config.beacons.enabled


def solo_order(config: ServiceConfig) -> tuple[int, ...]:
    """The sources (1-based) that get a solo slot: all of them, in order, when an
    identification phase runs; none with band-coded sources or identities from the home."""
    from service.pipeline.build import band_coded

    if band_coded(config) or config.identification.from_home:
        return ()
    return tuple(range(1, config.source_count() + 1))


@contextmanager
def scheduled_identification(config: ServiceConfig, source: FrameSource,
                             session: zenoh.Session, stop: threading.Event | None = None,
                             announce: bool = False) -> Iterator[FrameSource]:
    """``source`` as the service identifies from (a live capture, open).

    With ``identification.speakers = "bus"``: check that no other service is on the bus
    (``SchedulePublisher.check_alone``: before the caller's own liveliness token, or the one
    declared here when ``announce``), wait for the speaker nodes, publish a schedule
    starting ``SCHEDULE_LEAD_S`` from now and yield ``ScheduledStart`` of it; on exit the
    schedule is withdrawn. Else ``source`` itself.
    """
    ident = config.identification
    if not speakers_on_the_bus(config):
        yield source
        return
    publisher = SchedulePublisher(session, config.bus)
    token = None
    try:
        publisher.check_alone()
        if announce:
            token = declare_liveliness(session, key_layout(config.bus).service_alive)
        count = config.source_count()
        log.warning("waiting for the %d speaker nodes on %s/speaker/<k>", count,
                    key_layout(config.bus).alive_prefix)
        if not wait_for_speakers(session, config.bus, count, ident.speakers_timeout_s, stop):
            yield source  # stopped while waiting: the caller ends at once
            return
        schedule = IdentificationSchedule.starting(
            time.time_ns() + round(SCHEDULE_LEAD_S * 1e9), ident.seconds_per_source,
            ident.gap_s, solo_order(config))
        publisher.publish(schedule)
        log.info("identification schedule %s published on %s: starts in %g s, %d solo "
                 "slots of %g s", schedule.schedule_id, publisher.key, SCHEDULE_LEAD_S,
                 len(schedule.order), schedule.slot_s)
        yield ScheduledStart(source, schedule.start_ns, max(MAX_LATE_S, ident.gap_s))
    finally:
        publisher.close()
        if token is not None:
            token.undeclare()
