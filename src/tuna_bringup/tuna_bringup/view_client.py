"""A minimal Foxglove WebSocket client: the view as Foxglove sees it (tests, bench_view.py).

Speaks the protocol the SDK's server speaks (subprotocol ``foxglove.sdk.v1``): JSON control
messages (serverInfo, advertise, subscribe, ...) and binary data frames. Server data frame:
opcode 0x01, subscription id (uint32 LE), log time (uint64 LE, ns), payload. Client data
frame: opcode 0x01, client channel id (uint32 LE), payload.
"""

import asyncio
import json
import struct
import time
from typing import Dict, List, Optional, Tuple

import websockets

SUBPROTOCOL = 'foxglove.sdk.v1'
OP_MESSAGE_DATA = 0x01
UNKNOWN_CHANNEL = 'Unknown channel ID: '


class ViewClient:

    def __init__(self, ws) -> None:
        self.ws = ws
        self.server_info: Dict = {}
        self.channels: Dict[int, Dict] = {}      # advertised channel id -> channel
        self.subscriptions: Dict[int, int] = {}  # subscription id -> channel id
        self.control: List[Dict] = []            # other JSON messages (status, ...)
        self._next_sub = 1
        self._next_client_channel = 1

    @classmethod
    async def connect(cls, url: str, timeout: float = 30.0) -> 'ViewClient':
        """Connect (retrying until the server is up) and read its serverInfo."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                # proxy=None: the view is local; a proxy from the environment must not apply.
                ws = await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None,
                                              open_timeout=5, proxy=None)
                break
            except (OSError, asyncio.TimeoutError, websockets.InvalidHandshake):
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.1)
        client = cls(ws)
        while not client.server_info:
            await client.recv(timeout=max(1.0, deadline - time.monotonic()))
        return client

    async def recv(self, timeout: float = 5.0) -> Optional[Tuple[str, int, bytes]]:
        """The next frame; a data frame returns (topic, log time ns, payload), control frames
        update the bookkeeping and return None."""
        frame = await asyncio.wait_for(self.ws.recv(), timeout)
        if isinstance(frame, bytes):
            if frame[0] != OP_MESSAGE_DATA:
                return None
            sub_id, log_time = struct.unpack_from('<IQ', frame, 1)
            channel = self.channels.get(self.subscriptions.get(sub_id, -1), {})
            return channel.get('topic', ''), log_time, frame[13:]
        msg = json.loads(frame)
        op = msg.get('op')
        if op == 'serverInfo':
            self.server_info = msg
        elif op == 'advertise':
            for ch in msg['channels']:
                self.channels[ch['id']] = ch
        elif op == 'unadvertise':
            for cid in msg['channelIds']:
                self.channels.pop(cid, None)
        else:
            self.control.append(msg)
            # The SDK's server announces a channel to a client just before it accepts
            # subscriptions to it: a subscription sent at once can be refused; forget it, so
            # that the next subscribe tries again.
            text = msg.get('message', '') if op == 'status' else ''
            if text.startswith(UNKNOWN_CHANNEL):
                cid = int(text[len(UNKNOWN_CHANNEL):])
                self.subscriptions = {s: c for s, c in self.subscriptions.items() if c != cid}
        return None

    def channel_id(self, topic: str) -> Optional[int]:
        for cid, ch in self.channels.items():
            if ch['topic'] == topic:
                return cid
        return None

    async def subscribe(self, channel_ids) -> List[int]:
        subs = []
        for cid in channel_ids:
            if cid in self.subscriptions.values():
                continue
            sid = self._next_sub
            self._next_sub += 1
            self.subscriptions[sid] = cid
            subs.append({'id': sid, 'channelId': cid})
        if subs:
            await self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
        return [s['id'] for s in subs]

    async def subscribe_topics(self, topics) -> List[int]:
        """Subscribe to those of ``topics`` advertised and not subscribed yet."""
        return await self.subscribe([cid for cid, ch in self.channels.items()
                                     if ch['topic'] in topics])

    async def subscribe_all(self) -> List[int]:
        """Subscribe to every channel advertised so far (call again for later ones)."""
        return await self.subscribe(list(self.channels))

    async def advertise(self, topic: str, schema_name: str, encoding: str = 'cdr') -> int:
        cid = self._next_client_channel
        self._next_client_channel += 1
        await self.ws.send(json.dumps({'op': 'advertise', 'channels': [
            {'id': cid, 'topic': topic, 'encoding': encoding, 'schemaName': schema_name}]}))
        return cid

    async def publish(self, client_channel_id: int, payload: bytes) -> None:
        await self.ws.send(struct.pack('<BI', OP_MESSAGE_DATA, client_channel_id) + payload)

    async def request(self, msg: Dict) -> None:
        await self.ws.send(json.dumps(msg))

    async def close(self) -> None:
        await self.ws.close()
