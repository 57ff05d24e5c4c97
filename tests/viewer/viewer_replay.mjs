// Browser test of DIR/viewer.html (docs/viewer.md), run by ctest:
//   node viewer_replay.mjs PRESENTPOSTURES_CLI WORK_DIR
// Simulates a short session, replays it with --ink, opens viewer.html in
// headless Chromium (puppeteer-core, viewer/node_modules) and checks: no
// console errors; at chosen times the trace point the page holds equals
// trace_<setup>.csv's row and every joint equals the forward kinematics of
// motion_<setup>.bvh's row (1 mm quantisation); the held joints keep the
// replay's bone lengths; the 3-D canvas shows the skeleton's and the ink's colours,
// and no ink before the first stroke. Exits non-zero on any failure,
// including a missing node_modules (never a silent pass).
import {execFileSync} from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import {fileURLToPath} from 'node:url';
import {createRequire} from 'node:module';

const here = path.dirname(fileURLToPath(import.meta.url));
const viewerDir = path.resolve(here, '../../viewer');
const [cli, work] = process.argv.slice(2);
const fail = (message) => { console.error('FAIL: ' + message); process.exit(1); };
if (!cli || !work) fail('usage: node viewer_replay.mjs PRESENTPOSTURES_CLI WORK_DIR');
if (!fs.existsSync(path.join(viewerDir, 'node_modules', 'puppeteer-core')))
  fail('viewer/node_modules is missing: run bash scripts/install-viewer.sh (npm ci from viewer/package-lock.json)');
const require = createRequire(path.join(viewerDir, 'package.json'));
const puppeteer = require('puppeteer-core');

fs.rmSync(work, {recursive: true, force: true});
fs.mkdirSync(work, {recursive: true});
const session = path.join(work, 'session.xdf');
execFileSync(cli, ['simulate', '--seed', '21', '--setting', '1', '--duration-s', '30', '-o', session,
  '--truth', path.join(work, 'truth.csv')], {stdio: 'inherit'});
const out = path.join(work, 'out');
execFileSync(cli, ['replay', session, '--ink', '--out', out], {stdio: 'inherit'});
const report = JSON.parse(fs.readFileSync(path.join(out, 'report.json'), 'utf8'));
if (!report.viewer || !report.viewer.written) fail('replay wrote no viewer.html: ' + JSON.stringify(report.viewer));
if (!(report.ink && report.ink.strokes > 0)) fail('the replay found no ink: ' + JSON.stringify(report.ink));

function readTrace(setup) {
  const rows = new Map();
  const lines = fs.readFileSync(path.join(out, `trace_${setup}.csv`), 'utf8').trim().split('\n').slice(1);
  for (const line of lines) {
    const [t, x, y, z] = line.split(',');
    rows.set(Number(t).toFixed(3), [Number(x), Number(y), Number(z)]);
  }
  return rows;
}

// An independent oracle for every joint: forward kinematics of motion_<setup>.bvh (the BVH writer's
// output: offsets in metres, ZYX Euler channels in degrees, local rotations, row = replay frame;
// a BVH joint is its bone's base, the Kinect joint its tip).
function readBvh(setup) {
  const text = fs.readFileSync(path.join(out, `motion_${setup}.bvh`), 'utf8');
  const [hierarchy, motion] = text.split('MOTION');
  const joints = [];
  const stack = [];
  let last = null;
  for (const raw of hierarchy.split('\n')) {
    const line = raw.trim();
    const m = line.match(/^(ROOT|JOINT) (\S+)/);
    if (m) { last = {name: m[2], parent: stack.length ? stack[stack.length - 1] : -1, offset: null, channels: []}; joints.push(last); }
    else if (line.startsWith('End Site')) last = {end: joints[stack[stack.length - 1]], channels: []};
    else if (line === '{') stack.push(last.end ? -1 : joints.indexOf(last));
    else if (line === '}') stack.pop();
    else if (line.startsWith('OFFSET') && last) {
      const offset = line.split(/\s+/).slice(1).map(Number);
      if (last.end) last.end.endOffset = offset; else last.offset = offset;
    }
    else if (line.startsWith('CHANNELS') && last) last.channels = line.split(/\s+/).slice(2);
  }
  const rows = motion.trim().split('\n').slice(2).map((r) => r.trim().split(/\s+/).map(Number));
  return {joints, rows};
}
const rotation = (axis, degrees) => {
  const a = degrees * Math.PI / 180, c = Math.cos(a), s = Math.sin(a);
  if (axis === 'X') return [[1, 0, 0], [0, c, -s], [0, s, c]];
  if (axis === 'Y') return [[c, 0, s], [0, 1, 0], [-s, 0, c]];
  return [[c, -s, 0], [s, c, 0], [0, 0, 1]];
};
const mul = (a, b) => a.map((r) => [0, 1, 2].map((j) => r[0] * b[0][j] + r[1] * b[1][j] + r[2] * b[2][j]));
const apply = (m, v) => m.map((r) => r[0] * v[0] + r[1] * v[1] + r[2] * v[2]);
function bvhPositions(bvh, row) {
  const values = bvh.rows[row];
  let k = 0;
  const global = [], position = [], byName = {};
  bvh.joints.forEach((joint, i) => {
    let local = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
    let translation = joint.offset;
    for (const channel of joint.channels) {
      const v = values[k++];
      if (channel.endsWith('position')) { if (channel[0] === 'X') translation = [v, translation[1], translation[2]]; else if (channel[0] === 'Y') translation = [translation[0], v, translation[2]]; else translation = [translation[0], translation[1], v]; }
      else local = mul(local, rotation(channel[0], v));
    }
    const p = joint.parent;
    global[i] = p < 0 ? local : mul(global[p], local);
    position[i] = p < 0 ? translation : apply(global[p], translation).map((c, a) => c + position[p][a]);
  });
  // A BVH joint sits at its bone's base; a Kinect joint is the bone's tip: a child's base or the End Site.
  bvh.joints.forEach((joint, i) => {
    const child = bvh.joints.findIndex((c) => c.parent === i);
    byName[joint.name] = child >= 0 ? position[child]
        : apply(global[i], joint.endOffset).map((c, a) => c + position[i][a]);
  });
  return byName;
}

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
try {
  const page = await browser.newPage();
  await page.setViewport({width: 1200, height: 800});
  page.on('console', (m) => { if (m.type() === 'error') problems.push('console error: ' + m.text()); });
  page.on('pageerror', (e) => problems.push('page error: ' + e.message));
  page.on('request', (r) => { if (!r.url().startsWith('file:') && !r.url().startsWith('blob:') && !r.url().startsWith('data:')) problems.push('network request: ' + r.url()); });
  await page.goto('file://' + path.join(out, 'viewer.html'), {waitUntil: 'load', timeout: 120000});
  await page.waitForFunction('window.viewer && window.viewer.ready', {timeout: 120000});

  const info = await page.evaluate(() => ({frames: viewer.frameCount(), strokes: viewer.strokeCount()}));
  if (info.frames !== report.viewer.frames) problems.push(`page has ${info.frames} frames, report says ${report.viewer.frames}`);
  if (info.strokes !== report.ink.strokes) problems.push(`page has ${info.strokes} strokes, report says ${report.ink.strokes}`);

  // Joints at chosen times against the replay's trace CSVs; bone lengths against report.json.
  const setups = Object.keys(report.frames_without_trace);
  const lengths = report.bone_lengths_m;
  const data = await page.evaluate(() => JSON.parse(document.getElementById('viewer-data').textContent).joints);
  let compared = 0;
  for (const fraction of [0.4, 0.6, 0.8]) {
    const wanted = await page.evaluate((f) => viewer.timeMs(Math.floor(f * viewer.frameCount())), fraction);
    const shown = await page.evaluate((t) => viewer.setTime(t), wanted);
    if (shown !== wanted) problems.push(`setTime(${wanted}) showed ${shown}`);
    for (const setup of setups) {
      const row = readTrace(setup).get(Number(shown).toFixed(3));
      const held = await page.evaluate((s) => viewer.heldJoints(s), setup);
      if (!row || !held) { problems.push(`no row or no held joints for ${setup} at ${shown}`); continue; }
      const tracePoint = held[held.length - 1];
      if (Number.isNaN(row[0])) { if (tracePoint !== null) problems.push(`${setup} at ${shown}: page has a trace point, CSV none`); continue; }
      const error = tracePoint ? Math.max(...tracePoint.map((c, a) => Math.abs(c - row[a]))) : Infinity;
      if (!(error <= 0.0005 + 1e-9)) problems.push(`${setup} trace point at ${shown} ms: off by ${error} m`);
      // Every joint against the BVH's forward kinematics at the same replay frame.
      const bvh = readBvh(setup);
      const bvhRow = Math.round((shown - report.first_frame_ms) / report.frame_ms);
      const expected = bvhPositions(bvh, bvhRow);
      let worst = 0, worstJoint = '';
      data.forEach((name, j) => {
        if (!expected[name] || !held[j]) { worst = Infinity; return; }
        const e = Math.max(...held[j].map((c, a) => Math.abs(c - expected[name][a])));
        if (e > worst) { worst = e; worstJoint = name; }
      });
      if (!(worst <= 0.0005 + 1e-6)) problems.push(`${setup} joints at ${shown} ms: off the BVH's by up to ${worst} m (${worstJoint})`);
      for (const [name, length] of Object.entries(lengths)) {
        const j = data.indexOf(name);
        const parent = await page.evaluate((jj) => JSON.parse(document.getElementById('viewer-data').textContent).parents[jj], j);
        if (j < 0 || parent < 0 || !held[j] || !held[parent]) continue;
        const d = Math.hypot(...held[j].map((c, a) => c - held[parent][a]));
        if (Math.abs(d - length) > 0.002) problems.push(`${setup} bone ${name} at ${shown}: ${d} m, replay ${length} m`);
      }
      ++compared;
    }
  }
  if (compared < 3) problems.push(`compared only ${compared} frames`);

  // Pixels of the 3-D canvas: no ink before the first stroke, ink and joints at the end.
  const count = () => page.evaluate(() => {
    const source = document.querySelector('#scene canvas');
    const c = document.createElement('canvas');
    c.width = source.width; c.height = source.height;
    const g = c.getContext('2d');
    g.drawImage(source, 0, 0);
    const pixels = g.getImageData(0, 0, c.width, c.height).data;
    const near = (i, r, gg, b) => Math.abs(pixels[i] - r) < 40 && Math.abs(pixels[i + 1] - gg) < 40 && Math.abs(pixels[i + 2] - b) < 40;
    let ink = 0, tracked = 0, inferred = 0;
    for (let i = 0; i < pixels.length; i += 4) {
      if (near(i, 31, 58, 147)) ++ink;
      if (near(i, 44, 160, 44)) ++tracked;
      if (near(i, 255, 127, 14)) ++inferred;
    }
    return {ink, tracked, inferred, inkPoints: viewer.inkPointsShown};
  });
  await page.evaluate(() => viewer.setTime(viewer.timeMs(0)));
  const before = await count();
  // Half a second before the end: the Kinect's frames, moved earlier by its estimated latency,
  // end before the watches' last frames, so the very last frame has no tracked joint.
  await page.evaluate(() => viewer.setTime(viewer.timeMs(Math.max(0, viewer.frameCount() - 1 -
      Math.ceil(500 / JSON.parse(document.getElementById('viewer-data').textContent).frame_ms)))));
  const after = await count();
  await page.screenshot({path: path.join(work, 'viewer.png')});
  console.log('pixels before the ink:', JSON.stringify(before), 'at the end:', JSON.stringify(after));
  if (before.inkPoints !== 0 || before.ink > 20) problems.push('ink shown before the first stroke: ' + JSON.stringify(before));
  if (after.ink < 200) problems.push('too few ink pixels at the end: ' + JSON.stringify(after));
  if (after.tracked + after.inferred < 100) problems.push('too few joint pixels at the end: ' + JSON.stringify(after));
  // The toggle hides a skeleton.
  await page.evaluate(() => viewer.setVisible(viewer.heldJoints ? Object.keys(JSON.parse(document.getElementById('viewer-data').textContent).positions_mm_int16le)[0] : '', false));
  const hidden = await count();
  if (hidden.tracked + hidden.inferred > 20) problems.push('joints still drawn with the setup hidden: ' + JSON.stringify(hidden));
} finally {
  await browser.close();
}
if (problems.length) fail(problems.join('\n'));
console.log('viewer_replay: OK (' + report.viewer.frames + ' frames, ' + report.ink.strokes + ' strokes, ' + report.viewer.bytes + ' bytes)');
