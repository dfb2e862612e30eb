"""A real short run, its report, and report.html opened in headless chromium (DevTools protocol).

The page must load, every <img> must decode (complete with a natural width), and the
screenshot must show the page. Set TUNA_REPORT_SCREENSHOT=FILE to keep the screenshot
(docs/images/report.png is made that way).
"""

import asyncio
import base64
import json
import os
import re
import shutil
import subprocess
import time
import urllib.request

from conftest import next_domain, tuna
from PIL import Image
import websockets

WINDOW = (1000, 1500)


def _chromium() -> str:
    for name in ('chromium', 'chromium-browser', 'google-chrome'):
        path = shutil.which(name)
        if path:
            return path
    raise AssertionError('chromium is missing: run scripts/setup-test-tools.sh '
                         '(apt-get install chromium)')


class DevTools:
    """One page of a headless chromium, driven over its DevTools WebSocket."""

    def __init__(self, ws):
        self.ws = ws
        self.next_id = 0
        self.events = []

    async def call(self, method: str, **params):
        self.next_id += 1
        me = self.next_id
        await self.ws.send(json.dumps({'id': me, 'method': method, 'params': params}))
        while True:
            msg = json.loads(await asyncio.wait_for(self.ws.recv(), 60))
            if msg.get('id') == me:
                assert 'error' not in msg, (method, msg['error'])
                return msg['result']
            self.events.append(msg)

    async def wait_event(self, method: str, timeout: float = 60.0):
        for msg in self.events:
            if msg.get('method') == method:
                return msg
        end = time.monotonic() + timeout
        while True:
            msg = json.loads(await asyncio.wait_for(self.ws.recv(), end - time.monotonic()))
            self.events.append(msg)
            if msg.get('method') == method:
                return msg


CHECK_IMAGES = '''JSON.stringify(Array.from(document.images).map(i => ({
    id: i.id, ok: i.complete && i.naturalWidth > 0, w: i.naturalWidth, h: i.naturalHeight})))'''


async def _inspect(url: str, port: int) -> dict:
    with urllib.request.urlopen(f'http://127.0.0.1:{port}/json/list', timeout=10) as r:
        pages = [p for p in json.load(r) if p['type'] == 'page']
    async with websockets.connect(pages[0]['webSocketDebuggerUrl'], max_size=None) as ws:
        dt = DevTools(ws)
        await dt.call('Page.enable')
        await dt.call('Runtime.enable')
        await dt.call('Emulation.setDeviceMetricsOverride', width=WINDOW[0], height=WINDOW[1],
                      deviceScaleFactor=1, mobile=False)
        await dt.call('Page.navigate', url=url)
        await dt.wait_event('Page.loadEventFired')
        imgs = await dt.call('Runtime.evaluate', expression=CHECK_IMAGES, returnByValue=True)
        heads = await dt.call('Runtime.evaluate', returnByValue=True, expression=(
            'JSON.stringify(Array.from(document.querySelectorAll("h1, h2"))'
            '.map(h => h.textContent))'))
        pre = await dt.call('Runtime.evaluate', returnByValue=True,
                            expression='document.querySelector("pre").textContent')
        # The GIF plays: two captures of its box half a second apart differ.
        rect = await dt.call('Runtime.evaluate', returnByValue=True, expression=(
            'JSON.stringify(document.getElementById("fig-swim").getBoundingClientRect())'))
        r = json.loads(rect['result']['value'])
        clip = {'x': r['x'], 'y': r['y'], 'width': r['width'], 'height': r['height'],
                'scale': 1}
        swim = []
        for _ in range(2):
            await asyncio.sleep(0.5)
            swim.append((await dt.call('Page.captureScreenshot', format='png', clip=clip))['data'])
        await asyncio.sleep(1.0)   # the screenshot mid-swim rather than at rest
        shot = await dt.call('Page.captureScreenshot', format='png')
        errors = [e for e in dt.events if e.get('method') == 'Runtime.exceptionThrown']
        return {'images': json.loads(imgs['result']['value']),
                'headings': json.loads(heads['result']['value']),
                'summary': pre['result']['value'], 'png': shot['data'], 'swim': swim,
                'errors': errors}


def _open_in_chromium(page: str, profile: str) -> dict:
    browser = subprocess.Popen(
        [_chromium(), '--headless', '--no-sandbox', '--disable-gpu', '--hide-scrollbars',
         '--remote-debugging-port=0', f'--user-data-dir={profile}',
         f'--window-size={WINDOW[0]},{WINDOW[1]}', 'about:blank'],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        port = None
        end = time.monotonic() + 60.0
        while port is None and time.monotonic() < end:
            line = browser.stderr.readline()
            if not line and browser.poll() is not None:
                break
            m = re.search(r'DevTools listening on ws://[^:]+:(\d+)/', line)
            if m:
                port = int(m.group(1))
        assert port, 'chromium gave no DevTools port'
        return asyncio.run(_inspect('file://' + os.path.abspath(page), port))
    finally:
        browser.kill()
        browser.wait(timeout=10)


def test_report_html_renders_in_chromium(runs_dir, tmp_path):
    tuna('run', '--duration', 4, '--name', 'html', '--runs-dir', runs_dir,
         '--domain-id', next_domain(), '--no-status')
    run_dir = os.path.join(runs_dir, 'html')
    p = tuna('report', run_dir)
    assert 'report written' in p.stdout
    assert os.path.isfile(os.path.join(run_dir, 'report.md'))   # as before
    page = os.path.join(run_dir, 'report.html')
    got = _open_in_chromium(page, str(tmp_path / 'profile'))
    assert not got['errors'], got['errors']
    ids = [i['id'] for i in got['images']]
    assert ids == ['fig-swim', 'fig-path', 'fig-joints', 'fig-spectrum', 'fig-speed',
                   'fig-coils', 'fig-estimates'], ids
    for img in got['images']:
        assert img['ok'] and img['w'] > 100 and img['h'] > 100, img
    assert got['headings'][0] == 'Run html'
    assert 'The swim, seen from above' in got['headings']
    assert '=== tuna run summary' in got['summary'] and 'mean speed' in got['summary']
    assert got['swim'][0] != got['swim'][1], 'the swim GIF does not play'
    shot = tmp_path / 'report.png'
    shot.write_bytes(base64.b64decode(got['png']))
    im = Image.open(shot).convert('RGB')
    assert im.size == WINDOW
    # Not a blank page: the figures bring many colours.
    assert len(im.getcolors(maxcolors=1 << 20) or []) > 200
    keep = os.environ.get('TUNA_REPORT_SCREENSHOT')
    if keep:
        small = im.resize((WINDOW[0] * 3 // 5, WINDOW[1] * 3 // 5), Image.Resampling.LANCZOS)
        small.quantize(colors=128).save(keep, optimize=True)
