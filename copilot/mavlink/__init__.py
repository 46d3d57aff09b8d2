"""Sans-IO MAVLink: frames from bytes, routing, the SET_ATTITUDE_TARGET <-> u conversion,
the vehicle's state estimate, tlogs, and the proxy core that ties them together.

No sockets and no asyncio in here: every function takes bytes and the time, and returns
bytes and events (``copilot.links`` and ``copilot.proxy`` do the I/O).
"""
