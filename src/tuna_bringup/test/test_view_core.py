"""The view's core with the real SDK server and a real WebSocket client (no ROS)."""

import asyncio
import struct

from tuna_bringup.view_client import ViewClient
from tuna_bringup.view_core import (CAPABILITIES, ChannelBook, ParameterHooks,
                                    publisher_latched, PublishHooks, start_server,
                                    subscription_policy)

STRING_DEF = 'string data\n'


def cdr_string(text: str) -> bytes:
    raw = text.encode() + b'\0'
    return b'\x00\x01\x00\x00' + struct.pack('<I', len(raw)) + raw


def test_policies_match_every_publisher():
    assert subscription_policy([True, True], [True, True]) == (True, True)
    assert subscription_policy([True, False], [True, True]) == (False, True)
    assert subscription_policy([True], [False]) == (False, False)  # streams: best effort
    assert subscription_policy([True, True], [True, False]) == (False, False)
    assert publisher_latched([False, True]) and not publisher_latched([False])


async def _drain(client, seconds=0.4):
    got = []
    try:
        while True:
            m = await client.recv(timeout=seconds)
            if m is not None:
                got.append(m)
    except asyncio.TimeoutError:
        return got


def test_latched_messages_reach_a_late_subscriber_only():
    book = ChannelBook()
    server = start_server(book, '127.0.0.1', 0, 'test')
    try:
        book.add('/latched', 'std_msgs/msg/String', STRING_DEF, latched=True, depth=2)
        book.add('/stream', 'std_msgs/msg/String', STRING_DEF, latched=False)
        for i in range(3):
            book.forward('/latched', cdr_string(f'l{i}'), 100 + i)
        book.forward('/stream', cdr_string('s0'), 200)

        async def run():
            url = f'ws://127.0.0.1:{server.port}'
            early = await ViewClient.connect(url)
            await _drain(early, 0.3)
            assert early.server_info['capabilities'] == []
            ch = early.channel_id('/latched')
            schema = early.channels[ch]
            assert (schema['encoding'], schema['schemaEncoding'], schema['schemaName']) == (
                'cdr', 'ros2msg', 'std_msgs/msg/String')
            await early.subscribe([ch, early.channel_id('/stream')])
            got = await _drain(early)
            assert book.wanted() == {'/latched', '/stream'}
            # The last two of three (depth 2), with their receive times; no stream history.
            assert [(t, lt, p) for t, lt, p in got] == [
                ('/latched', 101, cdr_string('l1')), ('/latched', 102, cdr_string('l2'))]
            late = await ViewClient.connect(url)
            await _drain(late, 0.3)
            await late.subscribe([late.channel_id('/latched')])
            assert len(await _drain(late)) == 2
            assert await _drain(early) == []   # the early client gets no duplicate
            book.forward('/latched', cdr_string('l3'), 103)
            assert [m[1] for m in await _drain(early)] == [103]
            assert [m[1] for m in await _drain(late)] == [103]
            await early.close()
            await asyncio.sleep(0.3)
            assert book.wanted() == {'/latched'}   # the late client still watches it
            await late.close()
            await asyncio.sleep(0.3)
            assert book.wanted() == set()

        asyncio.run(run())
    finally:
        server.stop()
        book.close()


class _Publish(PublishHooks):
    def __init__(self):
        self.events = []

    def advertise(self, client_id, channel_id, topic, encoding, schema_name):
        self.events.append(('advertise', topic, encoding, schema_name))

    def unadvertise(self, client_id, channel_id):
        self.events.append(('unadvertise', channel_id))

    def message(self, client_id, channel_id, data):
        self.events.append(('message', channel_id, data))


class _Params(ParameterHooks):
    def __init__(self):
        self.values = {'/tuna/cpg.frequency': 3.0, '/tuna/cpg.amplitudes': [0.26, 0.12]}

    def get(self, names):
        return [(n, v) for n, v in self.values.items() if not names or n in names]

    def set(self, values):
        self.values.update(values)
        return values


def test_capabilities_are_granted_only_by_their_hooks():
    assert set(CAPABILITIES) == {'client_publish', 'parameters'}
    book = ChannelBook()
    pub, params = _Publish(), _Params()
    server = start_server(book, '127.0.0.1', 0, 'test', publish=pub, parameters=params,
                          time=True)
    try:
        async def run():
            client = await ViewClient.connect(f'ws://127.0.0.1:{server.port}')
            caps = set(client.server_info['capabilities'])
            assert {'clientPublish', 'parameters', 'time'} <= caps
            assert client.server_info['supportedEncodings'] == ['cdr']
            cid = await client.advertise('/tuna/gait_command', 'tuna_msgs/msg/GaitCommand')
            await client.publish(cid, b'\x00\x01\x00\x00abcd')
            await client.request({'op': 'getParameters', 'parameterNames': [], 'id': 'a'})
            await client.request({'op': 'setParameters', 'id': 'b', 'parameters': [
                {'name': '/tuna/cpg.frequency', 'value': 2, 'type': 'float64'}]})
            await _drain(client)
            await client.close()
            return client.control

        control = asyncio.run(run())
        assert pub.events[0] == ('advertise', '/tuna/gait_command', 'cdr',
                                 'tuna_msgs/msg/GaitCommand')
        assert pub.events[1] == ('message', 1, b'\x00\x01\x00\x00abcd')
        values = [m for m in control if m.get('op') == 'parameterValues']
        first = {p['name']: p for p in values[0]['parameters']}
        assert first['/tuna/cpg.frequency']['value'] == 3.0
        assert first['/tuna/cpg.amplitudes']['value'] == [0.26, 0.12]
        # A whole float set as 2 stays a float on the node's side.
        assert params.values['/tuna/cpg.frequency'] == 2.0
        assert isinstance(params.values['/tuna/cpg.frequency'], float)
    finally:
        server.stop()
        book.close()


def test_a_read_only_server_refuses_publishing_and_parameters():
    book = ChannelBook()
    server = start_server(book, '127.0.0.1', 0, 'test')
    try:
        async def run():
            client = await ViewClient.connect(f'ws://127.0.0.1:{server.port}')
            assert client.server_info['capabilities'] == []
            assert 'supportedEncodings' not in client.server_info
            cid = await client.advertise('/tuna/gait_command', 'tuna_msgs/msg/GaitCommand')
            await client.publish(cid, b'\x00\x01\x00\x00abcd')
            await client.request({'op': 'getParameters', 'parameterNames': [], 'id': 'a'})
            await _drain(client)
            await client.close()
            return [m['message'] for m in client.control if m.get('op') == 'status']

        refusals = asyncio.run(run())
        assert 'Server does not support clientPublish capability' in refusals
        assert 'Server does not support parameters capability' in refusals
    finally:
        server.stop()
        book.close()
