"""A guard in front of qtm-rt's packet parser, so that one bad packet costs one packet.

qtm-rt (3.1.0) frames the QTM TCP stream in ``Receiver.data_received`` and builds
each packet's object in ``Receiver._parse_received``, inside the protocol's
``data_received``, before any callback of ours runs. There, one hostile or corrupt
packet does one of these (measured on 3.1.0):

- a data packet shorter than its 16-byte header, or whose component header or
  component runs past its end: ``struct.error``; an unknown component type, packet
  type or event: ``ValueError``. asyncio closes the transport when ``data_received``
  raises: the connection ends and the station sees a mocap dropout;
- a data packet announcing 2^32 - 1 components of size 0: ``QRTPacket()`` reads the
  same header 2^32 - 1 times (about 45 min of the mocap thread at 0.6 s per 10^6);
- a packet header announcing a size below 8: the receiver's loop does not advance
  (size 0 spins for ever) or drifts out of step with the stream.

:class:`GuardedProtocol` is qtm-rt's own ``QTMProtocol`` whose ``data_received`` goes
through a :class:`GuardedReceiver` instead: it frames the stream itself, checks each
packet's raw bytes with :func:`packet_fault` and hands only packets qtm-rt can read to
qtm-rt's own ``_parse_received`` (which builds the packet object and dispatches it to
the protocol's handlers, as without the guard). A refused packet, and any exception
still escaping from qtm-rt for one packet, is reported to ``on_reject`` with the
reason and dropped; the connection and the packets after it go on.
:func:`open_connection` is ``qtm_rt.connect`` with such a protocol, so that every
inbound packet, from the first, passes the guard.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Container

import qtm_rt
from qtm_rt.packet import (
    QRTComponentType,
    QRTEvent,
    QRTPacketType,
    RT6DBodyEuler,
    RT6DBodyPosition,
    RT6DBodyResidual,
    RT6DBodyRotation,
    RT6DComponent,
    RTComponentData,
    RTDataQRTPacket,
    RTheader,
)
from qtm_rt.protocol import QTMProtocol
from qtm_rt.receiver import Receiver

MAX_PACKET_BYTES = 1 << 24
"""The largest packet taken (16 MiB, header included): far above any 6D frame or
parameter XML; a larger announced size is taken for lost framing, not buffered."""

_POSITION, _MATRIX, _EULER, _RESIDUAL = (
    part.format.size
    for part in (RT6DBodyPosition, RT6DBodyRotation, RT6DBodyEuler, RT6DBodyResidual)
)
SIXD_BODY_BYTES = {
    QRTComponentType.Component6d.value: _POSITION + _MATRIX,
    QRTComponentType.Component6dRes.value: _POSITION + _MATRIX + _RESIDUAL,
    QRTComponentType.Component6dEuler.value: _POSITION + _EULER,
    QRTComponentType.Component6dEulerRes.value: _POSITION + _EULER + _RESIDUAL,
}
"""Bytes per body of each 6D component kind, from qtm-rt's own structs (48, 52, 24, 28)."""

_COMPONENT_TYPES = frozenset(t.value for t in QRTComponentType)
_EVENTS = frozenset(e.value for e in QRTEvent)


def data_packet_fault(payload: bytes) -> str | None:
    """Why qtm-rt cannot safely read a data packet's payload (after the 8-byte packet
    header); None when it can.

    The checks follow ``QRTPacket.__init__`` and ``get_6d`` (qtm-rt 3.1.0, packet.py):

    - the ``<qII`` header (timestamp, frame number, component count) is there;
    - the count fits the bytes: each component needs its 8-byte ``<II`` header, so at
      most ``(len - 16) // 8`` (the 2^32 - 1 components loop);
    - each component header lies inside the packet, its size (which includes the
      header) is at least 8 (size 0 is the loop's other half) and the component ends
      inside the packet (qtm-rt's ``struct.error``);
    - its type is one qtm-rt knows (else ``ValueError``) and comes once (qtm-rt keeps
      the last silently: which one would be QTM's?);
    - a 6D component of any kind holds its ``<ihh`` header and ``body_count >= 0``
      bodies of its kind within its own size (else ``get_6d`` raises, or reads the
      next component's bytes as a body).

    Bounded by the payload: the loop runs at most ``(len - 16) // 8`` times.
    """
    if len(payload) < RTDataQRTPacket.size:
        return (
            f"data packet of {len(payload)} bytes, shorter than its "
            f"{RTDataQRTPacket.size}-byte header"
        )
    _, _, count = RTDataQRTPacket.unpack_from(payload, 0)
    room = (len(payload) - RTDataQRTPacket.size) // RTComponentData.size
    if count > room:
        return f"component count {count} > {room}, what the packet's {len(payload)} bytes hold"
    position = RTDataQRTPacket.size
    seen: set[int] = set()
    for i in range(count):
        if position + RTComponentData.size > len(payload):
            return f"component {i}'s header at byte {position} runs past {len(payload)}"
        size, ctype = RTComponentData.unpack_from(payload, position)
        if not RTComponentData.size <= size <= len(payload) - position:
            return (
                f"component {i} of size {size} at byte {position}: not within "
                f"{RTComponentData.size}..{len(payload) - position}"
            )
        if ctype not in _COMPONENT_TYPES:
            return f"component {i} of unknown type {ctype}"
        if ctype in seen:
            return f"component type {ctype} twice"
        seen.add(ctype)
        if ctype in SIXD_BODY_BYTES:
            fault = _sixd_fault(
                payload,
                position + RTComponentData.size,
                size - RTComponentData.size,
                SIXD_BODY_BYTES[ctype],
            )
            if fault is not None:
                return f"component {i} (6D, type {ctype}): {fault}"
        position += size
    return None


def _sixd_fault(payload: bytes, start: int, length: int, body_bytes: int) -> str | None:
    if length < RT6DComponent.format.size:
        return f"{length} bytes, shorter than its {RT6DComponent.format.size}-byte header"
    bodies = RT6DComponent.format.unpack_from(payload, start)[0]
    room = (length - RT6DComponent.format.size) // body_bytes
    if not 0 <= bodies <= room:
        return f"body count {bodies}, its {length} bytes hold 0..{room}"
    return None


def packet_fault(packet_type: int, payload: bytes, handled: Container[int]) -> str | None:
    """Why qtm-rt would raise on, loop on or have no use for one packet; None when it
    can take it.

    ``handled`` holds the packet types the protocol has a handler for: an unknown type
    makes qtm-rt raise ``ValueError``, a known one without a handler (C3D file,
    discover, QTM file, none) it logs and drops. Data packets are checked by
    :func:`data_packet_fault`; an event must be one byte naming a known event (else
    ``struct.error`` or ``ValueError``). Error, command and XML text is taken as is.
    """
    if packet_type not in handled:
        return f"packet type {packet_type}: qtm-rt has no handler for it"
    if packet_type == QRTPacketType.PacketData.value:
        return data_packet_fault(payload)
    if packet_type == QRTPacketType.PacketEvent.value and (
        len(payload) != 1 or payload[0] not in _EVENTS
    ):
        return f"event packet {payload[:8]!r}: not one byte naming a known event"
    return None


class GuardedReceiver(Receiver):
    """qtm-rt's ``Receiver`` with its own framing and a check before each parse.

    Parameters
    ----------
    handlers
        The protocol's handlers by :class:`qtm_rt.packet.QRTPacketType`, as qtm-rt
        gives its receiver.
    on_reject
        Called on the loop thread with the reason for each packet dropped.
    max_packet_bytes
        The largest packet size (header included) taken; see :data:`MAX_PACKET_BYTES`.

    Notes
    -----
    TCP gives no packet boundary but the size in each header. A size below 8 or above
    ``max_packet_bytes`` cannot be a packet: that header is dropped (one rejection)
    and reading resumes right after it. An injected header alone costs nothing more;
    a stream really out of step shows as a run of rejections and no frames, which the
    station's pose timeout answers. Nothing larger than ``max_packet_bytes`` is
    buffered.
    """

    def __init__(
        self,
        handlers: dict,
        on_reject: Callable[[str], None],
        max_packet_bytes: int = MAX_PACKET_BYTES,
    ) -> None:
        assert max_packet_bytes >= RTheader.size, f"max_packet_bytes = {max_packet_bytes} < 8"
        super().__init__(handlers)
        self._handled = frozenset(t.value for t in handlers)
        self._on_reject = on_reject
        self.max_packet_bytes = max_packet_bytes
        self._pending = bytearray()

    def data_received(self, data: bytes) -> None:
        """Frame ``data`` (any slice of the stream) into packets; check and parse each."""
        pending = self._pending
        pending += data
        start = 0
        while len(pending) - start >= RTheader.size:
            size, packet_type = RTheader.unpack_from(pending, start)
            if not RTheader.size <= size <= self.max_packet_bytes:
                self._on_reject(
                    f"packet header announces {size} bytes, not within "
                    f"{RTheader.size}..{self.max_packet_bytes}: header dropped"
                )
                start += RTheader.size
                continue
            if len(pending) - start < size:
                break
            payload = bytes(pending[start + RTheader.size : start + size])
            start += size
            self._take(packet_type, payload)
        del pending[:start]

    def _take(self, packet_type: int, payload: bytes) -> None:
        fault = packet_fault(packet_type, payload, self._handled)
        if fault is not None:
            self._on_reject(fault)
            return
        try:
            self._parse_received(payload, packet_type)  # qtm-rt's: build, then dispatch
        except Exception as exc:
            # Out of data_received, anything would end the connection (asyncio closes the
            # transport); whatever it is, it concerns this one packet only.
            self._on_reject(
                f"qtm-rt raised {type(exc).__name__} on a type {packet_type} packet: {exc}"
            )


class GuardedProtocol(QTMProtocol):
    """qtm-rt's ``QTMProtocol`` reading through a :class:`GuardedReceiver` (:attr:`guard`).

    Parameters are ``QTMProtocol``'s (``loop``, ``on_disconnect``, ``on_event``) and
    :class:`GuardedReceiver`'s (``on_reject``, ``max_packet_bytes``); ``on_data_end`` is
    called after the packets of each read of the stream were dispatched (a receiver that
    collects their frames hands them on together there).
    """

    def __init__(
        self,
        *,
        on_reject: Callable[[str], None],
        max_packet_bytes: int = MAX_PACKET_BYTES,
        loop: asyncio.AbstractEventLoop | None = None,
        on_disconnect: Callable | None = None,
        on_event: Callable | None = None,
        on_data_end: Callable[[], None] | None = None,
    ) -> None:
        super().__init__(loop=loop, on_disconnect=on_disconnect, on_event=on_event)
        self.guard = GuardedReceiver(self._handlers, on_reject, max_packet_bytes)
        self._on_data_end = on_data_end

    def data_received(self, data: bytes) -> None:
        """Route the stream through :attr:`guard` (qtm-rt's own goes to its receiver),
        then call ``on_data_end``: the packets of one read are all dispatched by then."""
        self.guard.data_received(data)
        if self._on_data_end is not None:
            self._on_data_end()


async def open_connection(
    host: str,
    port: int,
    protocol_factory: Callable[[], QTMProtocol],
    *,
    version: str = "1.25",
    timeout: float = 5.0,
) -> qtm_rt.QRTConnection:
    """``qtm_rt.connect`` (qrt.py, 3.1.0) with the protocol ``protocol_factory`` makes.

    Connects, sets the RT protocol ``version`` and returns the SDK's own
    ``QRTConnection`` (``timeout`` is its default command timeout, s). Raises
    ``OSError`` when nobody listens and ``ConnectionError`` when QTM refuses the
    version; ``qtm_rt.connect`` would log either and return None.
    """
    loop = asyncio.get_running_loop()
    transport, protocol = await loop.create_connection(protocol_factory, host, port)
    try:
        await protocol.set_version(version)
    except qtm_rt.QRTCommandException as exc:
        transport.close()
        raise ConnectionError(f"QTM refused RT protocol version {version}: {exc}") from exc
    except BaseException:
        transport.close()
        raise
    return qtm_rt.QRTConnection(protocol, timeout=timeout)
