"""Real pymavlink frames for the proxy tests: any message of the dialect, v1 or v2, signed or not."""

from __future__ import annotations

import random
import string

from pymavlink.dialects.v10 import all as mavlink1
from pymavlink.dialects.v20 import all as mavlink2

from copilot.rotations import quaternion_from_euler

KEY = bytes(range(32))  # a MAVLink 2 signing secret for the tests
_V1 = sorted(mavlink1.mavlink_map.values(), key=lambda cls: cls.id)
_V2 = sorted(mavlink2.mavlink_map.values(), key=lambda cls: cls.id)
_INT_RANGES = {
    "int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
    "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1), "uint8_t_mavlink_version": (0, 255),
}


def sender(version: int = 2, sysid: int = 255, compid: int = 190, signed: bool = False, link_id: int = 0):
    """A pymavlink MAVLink object that packs frames as (sysid, compid); only MAVLink 2 signs."""
    if signed and version != 2:
        raise ValueError("MAVLink 1 has no signing")
    mav = (mavlink2 if version == 2 else mavlink1).MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if signed:
        mav.signing.secret_key = KEY
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
    return mav


def _value(rng: random.Random, ftype: str, count: int):
    if ftype == "char":  # a char[n] string of up to n letters, or a single char
        n = rng.randint(0, count) if count else 1
        return "".join(rng.choice(string.ascii_letters) for _ in range(n)).encode()
    if ftype in ("float", "double"):
        one = lambda: round(rng.uniform(-1e4, 1e4), 3)  # noqa: E731
    else:
        low, high = _INT_RANGES[ftype]
        one = lambda: rng.randint(low, high)  # noqa: E731
    return [one() for _ in range(count)] if count else one()


_GUARDED = ("SET_ATTITUDE_TARGET", "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE")


def random_frame(rng: random.Random, mav, targets: tuple[int, ...] = (0,), message: str | None = None) -> bytes:
    """A valid frame of a random message type the sender's protocol version can carry.

    A ``target_system`` field, where the message has one, is drawn from ``targets``;
    ``message`` (e.g. "SET_ATTITUDE_TARGET") fixes the type instead. The commands the guard
    judges (SET_ATTITUDE_TARGET, MANUAL_CONTROL, RC_CHANNELS_OVERRIDE) come only when asked for,
    and then as commands it passes as they are.
    """
    if message == "SET_ATTITUDE_TARGET":
        return valid_attitude_target(rng, mav, rng.choice(targets))
    if message == "MANUAL_CONTROL":
        raw = mav.manual_control_encode(rng.choice(targets), *(rng.randint(-1000, 1000) for _ in range(2)),
                                        rng.randint(0, 1000), rng.randint(-1000, 1000), rng.getrandbits(16)).pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return raw
    classes = _V2 if isinstance(mav, mavlink2.MAVLink) else _V1
    if message is None:
        cls = rng.choice([c for c in classes if c.msgname not in _GUARDED])
    else:
        cls = next(c for c in classes if c.msgname == message)
    values = []
    for i, (name, ftype) in enumerate(zip(cls.fieldnames, cls.fieldtypes)):
        if name == "target_system":
            values.append(rng.choice(targets))
        else:
            values.append(_value(rng, ftype, cls.array_lengths[cls.orders[i]]))
    raw = cls(*values).pack(mav)
    mav.seq = (mav.seq + 1) % 256  # as pymavlink's send() would
    return raw


def mutate(rng: random.Random, raw: bytes) -> bytes:
    """What a fuzzer makes of a frame: one to three bit flips (header bytes often), or the frame cut short."""
    out = bytearray(raw)
    kind = rng.randrange(3)
    if kind == 0:
        for _ in range(rng.randint(1, 3)):
            out[rng.randrange(len(out))] ^= 1 << rng.randrange(8)
    elif kind == 1:
        out[rng.randrange(min(10, len(out)))] ^= 1 << rng.randrange(8)
    else:
        del out[rng.randrange(1, len(out)) :]
    return bytes(out)


FLYABLE_MASKS = (0, 4, 7, 128, 132)  # attitude (+ yaw rate or heading), attitude only, body rates (PX4 flies these)


def valid_attitude_target(rng: random.Random, mav, target_system: int = 1, target_component: int = 0) -> bytes:
    """A SET_ATTITUDE_TARGET a vehicle can fly: unit quaternion, finite rates, thrust 0..1, a flyable mask."""
    q = quaternion_from_euler(rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-3.1, 3.1))
    rates = [rng.uniform(-1, 1) for _ in range(3)]
    mask, thrust = rng.choice(FLYABLE_MASKS), rng.uniform(0, 1)
    fields = [rng.randint(0, 2**32 - 1), target_system, target_component, mask, q, *rates, thrust]
    raw = mav.set_attitude_target_encode(*fields).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return raw


class ProxyThread:
    """A ``Proxy`` on real sockets, in a thread with its own loop (and optionally the simulator in its own,
    ``sim.endpoint.VehicleThread``, as ``copilot demo`` runs it).

    ``with ProxyThread(config) as proxy:`` starts it; ``proxy.port(name)`` is a link's bound
    port; leaving the block cancels everything and closes the tlog.
    """

    def __init__(self, config, assist=None, vehicle_links=None):
        from copilot.loop_thread import LoopThread

        self.config, self.assist, self.vehicle_links = config, assist, vehicle_links
        self._thread = LoopThread(self._open, self._run)
        self._vehicle = None

    async def _open(self) -> None:
        from copilot.proxy import Proxy

        self.proxy = Proxy(self.config, self.assist)
        await self.proxy.start()
        if self.vehicle_links is not None:
            from sim.endpoint import VehicleThread
            from sim.vehicle import Vehicle

            self._vehicle = VehicleThread(Vehicle(), [url.format(vehicle_port=self.port("vehicle"))
                                                      for url in self.vehicle_links])
            self._vehicle.start()

    async def _run(self) -> None:
        try:
            await self.proxy.run()
        finally:
            if self._vehicle is not None:
                self._vehicle.stop()

    @property
    def loop(self):
        return self._thread.loop

    @property
    def error(self) -> BaseException | None:
        return self._thread.error

    def port(self, name: str) -> int:
        return self.proxy.links[name].address[1]

    def __enter__(self) -> "ProxyThread":
        try:
            self._thread.start(10)
        except Exception as error:
            raise RuntimeError(f"proxy did not start: {error!r}") from error
        return self

    def __exit__(self, *exc) -> None:
        """Stop (again: a no-op)."""
        self._thread.stop(10)
        if self.error:
            raise self.error


def drain(out: list, now: float, assist, proxy) -> list[bytes]:
    """Answer every tick in ``out`` with ``assist`` through the sans-IO ``proxy`` core, as the proxy's loop does;
    the bytes that went to the vehicle, in order (``out`` grows with what each answer releases)."""
    from copilot.mavlink.core import Tick

    to_vehicle = []
    for item in out:
        if isinstance(item, Tick):
            answer = assist.command(item)
            out += proxy.finish(item, answer.u, now, answer.fallback)
        elif item.endpoint == "vehicle":
            to_vehicle.append(item.data)
    return to_vehicle
