// Browser test of the live view (docs/viewer.md, "Live"), run by ctest:
//   node viewer_live.mjs VIEWER_LIVE_SERVER WORK_DIR
// Starts the server (a synthetic presenter streamed over WebSocket), opens
// its page in headless Chromium (puppeteer-core) and checks: no console
// errors; every frame sent arrives (at least 100 in 6 s at 30 fps); the page
// shows the frame it drew last with the positions sent; every stroke
// arrives; the latency from sending a frame to the page having drawn it
// (same machine, same clock; the page draws the newest frame once per
// display frame) is below 2000 ms for 95 % of the draws (generous: headless
// Chromium renders WebGL in software, on a loaded machine), and its median
// is printed. Exits non-zero on any failure, including a missing
// node_modules.
import {spawn} from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import {fileURLToPath} from 'node:url';
import {createRequire} from 'node:module';

const here = path.dirname(fileURLToPath(import.meta.url));
const viewerDir = path.resolve(here, '../../viewer');
const [server, work] = process.argv.slice(2);
const fail = (message) => { console.error('FAIL: ' + message); process.exit(1); };
if (!server || !work) fail('usage: node viewer_live.mjs VIEWER_LIVE_SERVER WORK_DIR');
if (!fs.existsSync(path.join(viewerDir, 'node_modules', 'puppeteer-core')))
  fail('viewer/node_modules is missing: run bash scripts/install-viewer.sh (npm ci from viewer/package-lock.json)');
const require = createRequire(path.join(viewerDir, 'package.json'));
const puppeteer = require('puppeteer-core');
fs.rmSync(work, {recursive: true, force: true});
fs.mkdirSync(work, {recursive: true});

const child = spawn(server, ['6'], {stdio: ['ignore', 'pipe', 'inherit']});
let output = '';
const port = await new Promise((resolve, reject) => {
  const timer = setTimeout(() => reject(new Error('no PORT line within 120 s')), 120000);
  child.stdout.on('data', (chunk) => {
    output += chunk;
    const m = output.match(/PORT (\d+)/);
    if (m) { clearTimeout(timer); resolve(Number(m[1])); }
  });
  child.on('exit', (code) => reject(new Error('server exited early: ' + code)));
}).catch((e) => fail(e.message));
const exited = new Promise((resolve) => child.on('exit', (code) => resolve(code)));

const browser = await puppeteer.launch({
  executablePath: '/usr/bin/chromium',
  headless: true,
  userDataDir: path.join(work, 'chromium-profile'),
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
    '--disable-background-networking', '--disable-component-update', '--disable-sync',
    '--use-gl=angle', '--use-angle=swiftshader', '--enable-unsafe-swiftshader'],
  protocolTimeout: 120000,
});
const problems = [];
let result = null;
try {
  const page = await browser.newPage();
  await page.setViewport({width: 800, height: 500});
  page.on('console', (m) => { if (m.type() === 'error') problems.push('console error: ' + m.text()); });
  page.on('pageerror', (e) => problems.push('page error: ' + e.message));
  await page.goto(`http://127.0.0.1:${port}/`, {waitUntil: 'load', timeout: 120000});
  await page.waitForFunction('window.viewer && window.viewer.ready', {timeout: 120000});
  // Several checks while streaming: the shown frame is the newest received, with its positions.
  for (let k = 0; k < 5; ++k) {
    await page.waitForFunction((n) => viewer.received >= n && viewer.lastShownMessage, {timeout: 120000}, 20 * (k + 1));
    const check = await page.evaluate(() => {
      const m = viewer.lastShownMessage;
      const shown = viewer.timeMs(viewer.currentFrame());
      let error = 0;
      for (const setup of Object.keys(m.positions_mm)) {
        const held = viewer.heldJoints(setup);
        m.positions_mm[setup].forEach((c, i) => {
          const h = held[Math.floor(i / 3)];
          error = Math.max(error, c === null ? (h === null ? 0 : Infinity) : Math.abs(h[i % 3] - c / 1000));
        });
      }
      return {sent: m.t_ms, shown, error};
    });
    if (check.sent !== check.shown) problems.push(`shows ${check.shown} ms, last drawn message ${check.sent} ms`);
    if (!(check.error < 1e-9)) problems.push(`held joints differ from the sent frame by ${check.error} m`);
  }
  await exited;
  result = await page.evaluate(() => ({received: viewer.received, strokes: viewer.strokeCount(),
    latencies: viewer.latencies.slice().sort((a, b) => a - b)}));
  await page.screenshot({path: path.join(work, 'viewer_live.png')});
} finally {
  await browser.close();
}
const sent = output.match(/SENT frames (\d+) strokes (\d+)/);
if (!sent) problems.push('the server did not report what it sent');
else {
  if (result.received !== Number(sent[1])) problems.push(`received ${result.received} frames, sent ${sent[1]}`);
  if (result.strokes !== Number(sent[2]) || result.strokes < 2) problems.push(`received ${result.strokes} strokes, sent ${sent[2]}`);
}
if (result.received < 100) problems.push(`only ${result.received} frames in 6 s`);
const l = result.latencies;
const median = l[Math.floor(l.length / 2)], p95 = l[Math.floor(0.95 * (l.length - 1))];
console.log(`viewer_live: ${result.received} frames, ${result.strokes} strokes; latency send -> drawn median ${median} ms, p95 ${p95} ms, max ${l[l.length - 1]} ms`);
if (!(p95 < 2000)) problems.push(`p95 latency ${p95} ms >= 2000 ms`);
if (problems.length) fail(problems.join('\n'));
console.log('viewer_live: OK');
