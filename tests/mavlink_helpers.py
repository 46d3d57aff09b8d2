"""Real pymavlink frames for the proxy tests: any message of the dialect, v1 or v2, signed or not."""

from __future__ import annotations

import random
import string

from pymavlink.dialects.v10 import all as mavlink1
from pymavlink.dialects.v20 import all as mavlink2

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


def random_frame(rng: random.Random, mav, targets: tuple[int, ...] = (0,)) -> bytes:
    """A valid frame of a random message type the sender's protocol version can carry.

    A ``target_system`` field, where the message has one, is drawn from ``targets``.
    """
    classes = _V2 if isinstance(mav, mavlink2.MAVLink) else _V1
    cls = rng.choice(classes)
    values = []
    for i, (name, ftype) in enumerate(zip(cls.fieldnames, cls.fieldtypes)):
        if name == "target_system":
            values.append(rng.choice(targets))
        else:
            values.append(_value(rng, ftype, cls.array_lengths[cls.orders[i]]))
    raw = cls(*values).pack(mav)
    mav.seq = (mav.seq + 1) % 256  # as pymavlink's send() would
    return raw
