// Browser test of the live view (docs/viewer.md, "Live"), run by ctest:
//   node viewer_live.mjs PRESENTPOSTURES_CLI WORK_DIR
// The real pipeline on loopback (127.0.0.1, every port chosen by the kernel):
// a simulated 30 s session (seed 21, setting 1) goes by `send` (the watches)
// and `send-kinect` (the bodies) into `presentpostures live --view-port 0
// --board SESSION --ink --out DIR`; its page is opened in headless Chromium
// (puppeteer-core, /usr/bin/chromium) before the senders start. Checks: no
// console or page errors; every frame and stroke live says it sent arrives
// (live's own count on stderr), the strokes are those of live's DIR/ink.inkml;
// the page shows the frame it drew last with exactly the positions sent; at
// several moments the trace point the page holds equals live's
// DIR/trace_<setup>.csv row of the frame shown (another output of the same
// frames, 1 mm quantisation); the latency from live sending a frame to the
// page having drawn it (same machine, same clock; the page draws the newest
// frame once per display frame) is below 2000 ms for 95 % of the draws
// (generous: headless Chromium renders WebGL in software, on a loaded
// machine); median, p95 and max are printed with live's own latency (frame
// time to sent). Exits non-zero on any failure, including a missing
// node_modules.
import {spawn, execFileSync} from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import {fileURLToPath} from 'node:url';
import {createRequire} from 'node:module';

const here = path.dirname(fileURLToPath(import.meta.url));
const viewerDir = path.resolve(here, '../../viewer');
const [cli, work] = process.argv.slice(2);
const fail = (message) => { console.error('FAIL: ' + message); process.exit(1); };
if (!cli || !work) fail('usage: node viewer_live.mjs PRESENTPOSTURES_CLI WORK_DIR');
if (!fs.existsSync(path.join(viewerDir, 'node_modules', 'puppeteer-core')))
  fail('viewer/node_modules is missing: run bash scripts/install-viewer.sh (npm ci from viewer/package-lock.json)');
const require = createRequire(path.join(viewerDir, 'package.json'));
const puppeteer = require('puppeteer-core');
fs.rmSync(work, {recursive: true, force: true});
fs.mkdirSync(work, {recursive: true});
const session = path.join(work, 'session.xdf'), out = path.join(work, 'live');
execFileSync(cli, ['simulate', '--seed', '21', '--setting', '1', '--duration-s', '30', '-o', session,
  '--truth', path.join(work, 'truth.csv')], {stdio: ['ignore', 'ignore', 'inherit']});

const children = [];
process.on('exit', () => { for (const c of children) if (c.exitCode === null) c.kill('SIGKILL'); });
const run = (args, name) => {
  const child = spawn(cli, args, {stdio: ['ignore', 'ignore', 'pipe']});
  children.push(child);
  child.stderrText = '';
  child.stderr.on('data', (chunk) => { child.stderrText += chunk; });
  child.exited = new Promise((resolve) => child.on('exit', (code, signal) => resolve(code ?? signal)));
  child.exited.then(() => fs.writeFileSync(path.join(work, name + '.err'), child.stderrText));
  return child;
};
const live = run(['live', '--bind', '127.0.0.1', '--watch-port', '0', '--kinect-port', '0', '--view-port', '0',
  '--board', session, '--ink', '--out', out, '--countdown-s', '1', '--pose-s', '1'], 'live');
const ports = await new Promise((resolve, reject) => {
  const timer = setTimeout(() => reject(new Error('live reported no ports within 120 s')), 120000);
  const look = () => {
    const watch = live.stderrText.match(/udp receiver on 127\.0\.0\.1:(\d+)/);
    const kinect = live.stderrText.match(/KinectV2-OSC receiver on 127\.0\.0\.1:(\d+)/);
    const view = live.stderrText.match(/viewer at http:\/\/127\.0\.0\.1:(\d+)\//);
    if (watch && kinect && view) {
      clearTimeout(timer);
      resolve({watch: watch[1], kinect: kinect[1], view: view[1]});
    }
  };
  live.stderr.on('data', look);
  live.exited.then((code) => reject(new Error('live exited early: ' + code + '\n' + live.stderrText)));
}).catch((e) => fail(e.message));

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
const samples = [];  // {t_ms, trace: {setup: [x, y, z] or null}}: what the page held
let result = null, liveCode = null;
try {
  const page = await browser.newPage();
  await page.setViewport({width: 800, height: 500});
  page.on('console', (m) => { if (m.type() === 'error') problems.push('console error: ' + m.text()); });
  page.on('pageerror', (e) => problems.push('page error: ' + e.message));
  await page.goto(`http://127.0.0.1:${ports.view}/`, {waitUntil: 'load', timeout: 120000});
  await page.waitForFunction('window.viewer && window.viewer.ready && window.viewer.connected', {timeout: 120000});
  const kinect = run(['send-kinect', session, '--format', 'xdf', '--to', `127.0.0.1:${ports.kinect}`], 'send_kinect');
  const watches = run(['send', session, '--to', `127.0.0.1:${ports.watch}`], 'send');
  // While streaming: the shown frame is the newest received, with its positions; the trace points held.
  for (let k = 0; k < 8; ++k) {
    await page.waitForFunction((n) => viewer.received >= n && viewer.lastShownMessage, {timeout: 120000},
      60 * (k + 1));
    const check = await page.evaluate(() => {
      const m = viewer.lastShownMessage;
      const shown = viewer.timeMs(viewer.currentFrame());
      let error = 0;
      const trace = {};
      for (const setup of Object.keys(m.positions_mm)) {
        const held = viewer.heldJoints(setup);
        m.positions_mm[setup].forEach((c, i) => {
          const h = held[Math.floor(i / 3)];
          error = Math.max(error, c === null ? (h === null ? 0 : Infinity) : Math.abs(h[i % 3] - c / 1000));
        });
        trace[setup] = held[held.length - 1];
      }
      return {sent: m.t_ms, shown, error, trace};
    });
    if (check.sent !== check.shown) problems.push(`shows ${check.shown} ms, last drawn message ${check.sent} ms`);
    if (!(check.error < 1e-9)) problems.push(`held joints differ from the sent frame by ${check.error} m`);
    samples.push({t_ms: check.shown, trace: check.trace});
  }
  const codes = await Promise.all([kinect.exited, watches.exited]);
  if (codes.some((c) => c !== 0)) problems.push(`senders exited with ${codes}`);
  await new Promise((resolve) => setTimeout(resolve, 1000));
  live.kill('SIGINT');
  liveCode = await live.exited;
  // The last frames and strokes left before live closed the socket; let the page take them.
  await new Promise((resolve) => setTimeout(resolve, 2000));
  result = await page.evaluate(() => ({received: viewer.received, strokes: viewer.strokeCount(),
    latencies: viewer.latencies.slice().sort((a, b) => a - b)}));
  await page.screenshot({path: path.join(work, 'viewer_live.png')});
} catch (e) {
  problems.push(String(e));
} finally {
  await browser.close();
}
if (!result) fail(problems.join('\n') + '\n--- live stderr (end):\n' + live.stderrText.slice(-3000));
if (liveCode !== 0) problems.push(`live exited with ${liveCode}`);
const stderr = live.stderrText;
const sent = [...stderr.matchAll(/viewer: \d+ clients, (\d+) frames, (\d+) strokes sent/g)].pop();
const inkml = fs.existsSync(path.join(out, 'ink.inkml')) ? fs.readFileSync(path.join(out, 'ink.inkml'), 'utf8') : '';
const inkmlStrokes = (inkml.match(/<trace /g) || []).length;
if (!sent) problems.push('live did not report what it sent');
else {
  if (result.received !== Number(sent[1])) problems.push(`received ${result.received} frames, live sent ${sent[1]}`);
  if (result.strokes !== Number(sent[2])) problems.push(`received ${result.strokes} strokes, live sent ${sent[2]}`);
}
if (result.strokes < 2 || result.strokes !== inkmlStrokes)
  problems.push(`${result.strokes} strokes in the page, ${inkmlStrokes} in live's ink.inkml`);
if (result.received < 300) problems.push(`only ${result.received} frames in 30 s`);
// The trace points the page held against live's trace CSVs (t_ms,x,y,z) at the frame shown.
let compared = 0, worst = 0;
for (const setup of Object.keys(samples[0].trace)) {
  const rows = new Map();
  for (const line of fs.readFileSync(path.join(out, `trace_${setup}.csv`), 'utf8').split('\n').slice(1)) {
    const f = line.split(',');
    if (f.length === 4) rows.set(Number(f[0]).toFixed(3), f.slice(1).map(Number));
  }
  for (const s of samples) {
    const row = rows.get(s.t_ms.toFixed(3));
    if (!row) { problems.push(`no trace_${setup}.csv row at ${s.t_ms} ms`); continue; }
    const held = s.trace[setup];
    if (held === null) { if (!row.some(Number.isNaN)) problems.push(`${setup} at ${s.t_ms} ms: page holds no trace point`); continue; }
    const error = Math.max(...held.map((c, a) => Math.abs(c - row[a])));
    worst = Math.max(worst, error);
    ++compared;
    if (!(error <= 0.0005 + 1e-9)) problems.push(`${setup} at ${s.t_ms} ms: page ${held}, trace CSV ${row}`);
  }
}
if (compared < samples.length) problems.push(`only ${compared} trace points compared`);
const l = result.latencies;
const median = l[Math.floor(l.length / 2)], p95 = l[Math.floor(0.95 * (l.length - 1))];
const seconds = [...stderr.matchAll(/frames: .* latency (p50 [^\n]*)/g)].map((m) => m[1]);
const pipeline = seconds[Math.floor(seconds.length / 2)];  // a second in the middle of the session
console.log(`viewer_live: ${result.received} frames, ${result.strokes} strokes (live sent ${sent ? sent[1] : '?'}, ` +
  `${sent ? sent[2] : '?'}); ${compared} held trace points equal live's trace CSV (worst ${(worst * 1000).toFixed(2)} mm); ` +
  `latency send -> drawn median ${median} ms, p95 ${p95} ms, max ${l[l.length - 1]} ms; live's frame time -> sent: ${pipeline}`);
if (!(p95 < 2000)) problems.push(`p95 latency ${p95} ms >= 2000 ms`);
if (problems.length) fail(problems.join('\n'));
console.log('viewer_live: OK');
