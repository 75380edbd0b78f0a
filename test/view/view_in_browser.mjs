// SPDX-License-Identifier: BSD-3-Clause
// The view in a real browser (ctest label "view", docs/view.md): starts
// ballchain_sim (500 frames/s, with its truth), ballchain_server and
// ballchain_view on real LCM (run it inside test/server/netns_run.sh), opens
// the page in Debian's headless Chromium through playwright-core and checks
// what window.ballchainView.state says is drawn: the chain, the truth, the
// four sensors with both field arrows, the tip's ellipsoid, and that it
// moves with the stream. Then the things a bench user does to a page:
// reload it, leave a stream stalled (a client that never reads), close the
// tab, kill the browser. Throughout, the server must estimate >= 99 % of
// 500 frames/s (its STATUS reports while the page is open, as the page
// shows them), and the view must keep serving. Bad inputs are one line and exit 1; a
// recording of the streams (lcm-logger) replays. Writes a screenshot.
//
//   node view_in_browser.mjs --bin-dir BUILD --setup FILE --node-modules DIR --out DIR --lcm-logger EXE
//   (BALLCHAIN_VIEW_SCREENSHOT=PATH overrides where the screenshot goes)
import { spawn } from 'node:child_process';
import { createRequire } from 'node:module';
import { mkdtempSync, rmSync, writeFileSync } from 'node:fs';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';

const args = Object.fromEntries(process.argv.slice(2).reduce((pairs, a, i, all) =>
  (a.startsWith('--') ? [...pairs, [a.slice(2), all[i + 1]]] : pairs), []));
for (const required of ['bin-dir', 'setup', 'node-modules', 'out', 'lcm-logger']) {
  if (!args[required]) { console.error(`view_in_browser: --${required} is required`); process.exit(2); }
}
if (process.env.BALLCHAIN_TEST_NO_MULTICAST) {
  console.log('view_in_browser: no multicast route and no network namespace: skipped');
  process.exit(0);
}
const { chromium } = createRequire(path.join(args['node-modules'], 'noop.js'))('playwright-core');
// A board's timing does not depend on the host's load; the simulated
// board's does. So as root the sim, which stands in for the board, runs at
// nice -5 (BALLCHAIN_VIEW_TEST_NICE=0: at nice 0, as the demo runs it); the
// server runs at nice 0 beside the view and a browser that is a desktop
// user's: the test measures what the view costs the estimator (docs/view.md,
// "Cost").
const PRIORITY = Number(process.env.BALLCHAIN_VIEW_TEST_NICE ?? (process.getuid() === 0 ? -5 : 0));
const RATE_HZ = 500, MIN_ESTIMATE_FRACTION = 0.99, NUM_SENSORS = 4;
const LCM_URL = 'udpm://239.255.76.67:7667?ttl=0';
const bin = (app, name) => path.join(args['bin-dir'], 'apps', app, name);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const work = mkdtempSync(path.join(os.tmpdir(), 'ballchain_view_test_'));
const children = [];
const started = Date.now();
let failures = 0;

function check(ok, what) {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (!ok) failures += 1;
}

// A child (under `nice -n NICE` when NICE is not 0) with its stdout and
// stderr collected. Under setpriv --pdeathsig: a test killed by its runner
// (a timeout, Ctrl-C on ctest) takes its sim, server and view along instead
// of leaving them to load the machine for the tests after it.
function start(name, exe, argv, nice = 0) {
  const command = nice ? ['nice', '-n', `${nice}`, exe, ...argv] : [exe, ...argv];
  const child = spawn('setpriv', ['--pdeathsig', 'TERM', '--', ...command], { stdio: ['ignore', 'pipe', 'pipe'] });
  const p = { name, child, stdout: '', stderr: '', exited: new Promise((r) => child.on('exit', (code) => r(code))) };
  child.stdout.on('data', (d) => { p.stdout += d; });
  child.stderr.on('data', (d) => { p.stderr += d; });
  children.push(p);
  return p;
}
async function waitFor(what, predicate, timeoutMs = 10000) {
  const deadline = Date.now() + timeoutMs;
  for (;;) {
    const value = await predicate();
    if (value) return value;
    if (Date.now() > deadline) throw new Error(`timed out waiting for ${what}`);
    await sleep(50);
  }
}
async function stop(p) {
  p.child.kill('SIGINT');
  return Promise.race([p.exited, sleep(5000).then(() => { p.child.kill('SIGKILL'); return 'killed'; })]);
}

// The server's STATUS reports (1 Hz, each on the second before it) as the
// page draws them, from the page's first load until the browser is killed.
function statusSampler(page) {
  const reports = new Map();  // by the report's utime
  let running = true;
  const loop = (async () => {
    while (running) {
      await sleep(250);
      const st = await page.evaluate(() => window.ballchainView.state.serverStatus).catch(() => null);  // reloading
      if (running && st) reports.set(st.utime, { frame: st.frame_rate_hz, estimate: st.estimate_rate_hz });
    }
  })();
  return { stop: async () => { running = false; await loop; return [...reports.values()]; } };
}

// A client that asks for the stream and never reads it: its socket fills and
// the view must drop it on its own (send timeout) without anyone else noticing.
function stalledClient(port) {
  const socket = net.connect(port, '127.0.0.1', () => socket.write(`GET /events HTTP/1.1\r\nHost: 127.0.0.1:${port}\r\n\r\n`));
  socket.pause();
  socket.on('error', () => {});
  return socket;
}

async function viewUrl(view) {
  return waitFor('view: URL', () => (view.stdout.match(/^view: (http:\S+)/m) || [])[1]);
}

// The first `count` snapshots of a view's stream, parsed.
async function readSnapshots(url, count) {
  const response = await fetch(`${url}events`);
  const reader = response.body.getReader();
  const decoder = new TextDecoder();
  const snapshots = [];
  let text = '';
  while (snapshots.length < count) {
    const { value, done } = await reader.read();
    if (done) break;
    text += decoder.decode(value, { stream: true });
    let end;
    while ((end = text.indexOf('\n\n')) >= 0) {
      const event = text.slice(0, end);
      text = text.slice(end + 2);
      if (event.startsWith('data: ')) snapshots.push(JSON.parse(event.slice(6)));
    }
  }
  await reader.cancel();
  return snapshots;
}

// Every bad input is one line and exit 1: a port in use, a file that is not an lcm log.
async function checkInputErrors(busyPort) {
  const run = async (argv) => {
    const p = start('ballchain_view', bin('ballchain_view', 'ballchain_view'), ['--setup', args.setup, ...argv]);
    return { code: await p.exited, stderr: p.stderr.trim() };
  };
  const busy = await run(['--lcm-url', LCM_URL, '--port', `${busyPort}`]);
  check(busy.code === 1 && /^ballchain_view: 127\.0\.0\.1:\d+: Address already in use/.test(busy.stderr),
    `a port in use: exit ${busy.code}, "${busy.stderr}"`);
  const notLog = await run(['--replay', args.setup, '--port', '0']);
  check(notLog.code === 1 && /not an lcm log/.test(notLog.stderr), `not an lcm log: exit ${notLog.code}, "${notLog.stderr}"`);
}

// The recording, replayed: the same scene, moving, without LCM.
async function checkReplay(log) {
  const replay = start('ballchain_view (replay)', bin('ballchain_view', 'ballchain_view'),
    ['--setup', args.setup, '--replay', log, '--port', '0']);
  const snapshots = await readSnapshots(await viewUrl(replay), 20);
  const first = snapshots[0], last = snapshots[snapshots.length - 1];
  check(snapshots.length === 20 && last.shape !== null && last.truth !== null && last.sensors.length === NUM_SENSORS &&
    last.shape.ellipsoid !== null && last.shape.seq > first.shape.seq && last.shape.model === 'constant_curvature' &&
    last.shape.params.length === 2 && last.shape.params_std.length === 2 &&
    last.sensors.every((s) => s.model_uT !== null),
    `the replay of the recording: seq ${first.shape && first.shape.seq} -> ${last.shape && last.shape.seq}, truth, ellipsoid, model and params`);
  check((await stop(replay)) === 0, 'the replaying view stopped cleanly');
}

async function main() {
  const setup = args.setup;
  const sim = start('ballchain_sim', bin('ballchain_sim', 'ballchain_sim'), ['--setup', setup, '--rate-hz', `${RATE_HZ}`,
    '--trajectory', 'sweep', '--noise-uT', '3', '--lcm-url', LCM_URL, '--link', path.join(work, 'board')], PRIORITY);
  await waitFor('the simulated board', () => sim.stdout.includes('pty: '));
  const server = start('ballchain_server', bin('ballchain_server', 'ballchain_server'),
    ['--setup', setup, '--device', path.join(work, 'board'), '--baud', '1000000', '--lcm-url', LCM_URL]);
  const view = start('ballchain_view', bin('ballchain_view', 'ballchain_view'),
    ['--setup', setup, '--lcm-url', LCM_URL, '--port', '0']);
  const url = await viewUrl(view);
  const port = Number(new URL(url).port);
  console.log(`view at ${url}; sim at nice ${PRIORITY}, server at nice 0`);
  // A recording of the streams, replayed by a second view at the end.
  const log = path.join(work, 'streams.lcmlog');
  const logger = start('lcm-logger', args['lcm-logger'], ['-q', `--lcm-url=${LCM_URL}`, '-c', 'BALLCHAIN_(SHAPE|RAW|STATUS|TRUTH)', log]);

  // Chromium run by root raises its compositor and GPU threads to nice -8
  // (CAP_SYS_NICE lets it), above the estimator; a desktop user's browser
  // cannot. Without that capability the test's browser is a user's.
  const browserExe = path.join(work, 'chromium');
  writeFileSync(browserExe, '#!/bin/sh\nexec setpriv --inh-caps=-sys_nice --bounding-set=-sys_nice /usr/bin/chromium "$@"\n',
    { mode: 0o755 });
  // A browser server: the test can kill its process outright later.
  const browserServer = await chromium.launchServer({
    executablePath: browserExe,
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
           '--disable-component-update', '--disable-sync', '--use-angle=swiftshader', '--enable-unsafe-swiftshader'],
  });
  const browser = await chromium.connect(browserServer.wsEndpoint());
  const context = await browser.newContext({ viewport: { width: 1280, height: 800 } });
  const page = await context.newPage();
  const pageErrors = [];
  page.on('pageerror', (e) => pageErrors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') pageErrors.push(m.text()); });
  await page.goto(url);
  const sampler = statusSampler(page);
  const state = () => page.evaluate(() => ({ ...window.ballchainView.state }));
  await waitFor('the page to draw the chain', async () => (await state()).chainSpheres > 0 && (await state()).trueSpheres > 0, 15000);
  await sleep(1500);  // a full second of fps, the trail and the plot filled

  const a = await state();
  await sleep(1000);
  const b = await state();
  console.log(`page state: ${JSON.stringify({ ...b, serverStatus: undefined })}`);
  check(b.error === null && pageErrors.length === 0, `no page errors ${JSON.stringify(pageErrors)}`);
  check(b.connected, 'the page is connected to the stream');
  check(b.chainSpheres === 10, `the estimated chain: ${b.chainSpheres} spheres (10 balls)`);
  check(b.trueSpheres === 10, `the true chain: ${b.trueSpheres} spheres`);
  check(b.sensors === NUM_SENSORS && b.measuredArrows === NUM_SENSORS && b.modelArrows === NUM_SENSORS,
    `${b.sensors} sensors, ${b.measuredArrows} measured and ${b.modelArrows} model field arrows`);
  check(b.ellipsoid, 'the tip covariance ellipsoid is drawn');
  const modelRow = await page.evaluate(() => document.getElementById('model').textContent);
  check(/^constant_curvature \[-?\d+\.\d{3}( ± \d+\.\d{3})?, -?\d+\.\d{3}( ± \d+\.\d{3})?\]$/.test(modelRow),
    `the panel shows the model and its parameters (with their sigmas when known): "${modelRow}"`);
  check(b.tipErrorMm !== null && b.tipErrorMm < 10, `tip error against the truth of the same frame: ${b.tipErrorMm} mm`);
  check(b.lastSeq !== a.lastSeq && b.lastSeq > a.lastSeq, `it moves with the stream: seq ${a.lastSeq} -> ${b.lastSeq}`);
  check(Math.hypot(...b.tip_m.map((v, i) => v - a.tip_m[i])) > 1e-4, `the tip moved: ${a.tip_m} -> ${b.tip_m}`);
  check(b.snapshots - a.snapshots >= 25, `${b.snapshots - a.snapshots} snapshots in 1 s`);
  check(b.framesDrawn - a.framesDrawn >= 25, `${b.framesDrawn - a.framesDrawn} frames drawn in 1 s (fps ${b.fps.toFixed(1)})`);
  check(b.trailPoints > 10, `the tip's trail: ${b.trailPoints} points`);
  const fpsOpen = b.fps;
  check((await stop(logger)) === 0, 'lcm-logger recorded the streams');
  await sleep(3000);

  // A reload: a new stream, the old one dropped; the page comes back whole.
  await page.reload();
  await waitFor('the reloaded page to draw', async () => (await state()).chainSpheres === 10 && (await state()).ellipsoid, 15000);
  check(true, 'the reloaded page draws the chain and the ellipsoid');
  // A stalled client for a while, next to the open page.
  const stalled = stalledClient(port);
  await sleep(4000);
  const c = await state();
  check(c.connected && c.fps >= 25, `the page keeps drawing beside a stalled client (fps ${c.fps.toFixed(1)})`);
  stalled.destroy();
  // A second tab, closed; then the browser killed outright (its sockets dropped).
  const tab = await context.newPage();
  await tab.goto(url);
  await waitFor('the second tab', async () => (await tab.evaluate(() => window.ballchainView.state.snapshots)) > 0);
  await tab.close();
  await sleep(2000);
  // The screenshot last: capturing and encoding it is the test's work, not the page's.
  const screenshot = process.env.BALLCHAIN_VIEW_SCREENSHOT || path.join(args.out, 'view.png');
  await page.screenshot({ path: screenshot });
  console.log(`screenshot: ${screenshot}`);
  const estimateRates = await sampler.stop();
  browserServer.process().kill('SIGKILL');
  await sleep(1500);
  const scene = await fetch(`${url}scene.json`).then((r) => r.json()).catch(() => null);
  check(scene !== null && scene.num_balls === 10, 'the view still serves after the browser was killed');

  // The estimator was not slowed: its mean estimate rate over the seconds
  // the page was open (its loading, the reload, the stalled client and the
  // second tab included).
  const mean = estimateRates.reduce((sum, r) => sum + r.estimate, 0) / Math.max(1, estimateRates.length);
  const worst = estimateRates.reduce((m, r) => Math.min(m, r.estimate), Infinity);
  console.log(`server STATUS with the page open (frames/s / estimates/s): ${estimateRates.map((r) => `${r.frame.toFixed(0)}/${r.estimate.toFixed(0)}`).join(' ')}`);
  check(estimateRates.length >= 12 && mean >= MIN_ESTIMATE_FRACTION * RATE_HZ,
    `server estimate rate with the page open: mean ${mean.toFixed(1)} /s, min ${worst.toFixed(1)} /s over ${estimateRates.length} s (mean >= ${MIN_ESTIMATE_FRACTION * RATE_HZ})`);
  await checkInputErrors(port);
  for (const p of [view, server, sim]) check((await stop(p)) === 0, `${p.name} stopped cleanly`);
  const summary = server.stderr.match(/frames_ok (\d+).*?estimates (\d+) \(converged \d+, skipped frames (\d+)\)/);
  check(summary !== null, `the server's summary: ${(server.stderr.match(/stopped:.*/) || [''])[0]}`);
  if (summary) {
    const [ok, estimates] = [Number(summary[1]), Number(summary[2])];
    // For the record: the whole run, the browser's start included.
    console.log(`server estimated ${estimates} of ${ok} frames over the whole run (${(100 * estimates / ok).toFixed(2)} %)`);
  }
  console.log(`view: ${(view.stderr.match(/stopped:.*/) || [''])[0]}`);
  await checkReplay(log);
  console.log(`measured: page fps ${fpsOpen.toFixed(1)}, server estimate rate mean ${mean.toFixed(1)} /s (min ${worst.toFixed(1)}), test ${((Date.now() - started) / 1000).toFixed(1)} s`);
}

try {
  await main();
} catch (e) {
  console.log(`FAIL ${e.stack || e}`);
  failures += 1;
  for (const p of children) console.log(`--- ${p.name} stderr:\n${p.stderr}`);
} finally {
  for (const p of children) p.child.kill('SIGKILL');
  rmSync(work, { recursive: true, force: true });
}
console.log(failures === 0 ? 'view_in_browser: passed' : `view_in_browser: ${failures} failed`);
process.exit(failures === 0 ? 0 : 1);
