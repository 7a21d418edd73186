// Browser test of the viewer: Debian chromium headless through playwright-core (no browser
// download), WebGL through SwiftShader. Serves TILESET with serve_for_test (citylod_serve), loads
// the viewer with TilesetValidationPlugin on, flies the viewer's scripted camera path and records
// time to first frame, bytes and requests until the view is complete at a fixed screen-space error,
// frames per second, console warnings/errors, failed and off-machine requests, and a screenshot
// that must not be empty. Writes a JSON result; exits non-zero on any failure.
//
// node tests/viewer/browser_test.mjs --serve BIN --tileset DIR --out RESULT.json
//      [--screenshot SHOT.png] [--error-target 16] [--name NAME] [--timeout-s 150]
//      [--validate-all 0|1]       (1, the default: also load everything at error target 0 so
//                                  TilesetValidationPlugin sees more tiles)
//      [--expect-console REGEX]   (negative control: passes only if some console warning or
//                                  error matches REGEX; those are then not counted as problems)
import { spawn } from 'node:child_process';
import { mkdirSync, readFileSync, writeFileSync } from 'node:fs';
import { dirname, resolve } from 'node:path';
import { inflateSync } from 'node:zlib';
import { chromium } from 'playwright-core';

const args = Object.fromEntries(process.argv.slice(2).reduce((acc, a, i, all) => {
  if (a.startsWith('--')) acc.push([a.slice(2), all[i + 1]]);
  return acc;
}, []));
for (const k of ['serve', 'tileset', 'out']) {
  if (!args[k]) { console.error(`missing --${k}`); process.exit(2); }
}
const errorTarget = Number(args['error-target'] || 16);
const timeoutMs = Number(args['timeout-s'] || 150) * 1000;
const name = args.name || 'tileset';
const outPath = resolve(args.out);
const shotPath = resolve(args.screenshot || outPath.replace(/\.json$/, '') + '.png');
const width = 1280, height = 720;
const BACKGROUND = [0x1d, 0x21, 0x26];  // the viewer's clear colour
// Console messages that do not fail the test, each with why. 3d-tiles-renderer 0.5.3 prints this
// for every tileset whose asset.version is 1.1 (it names no feature of ours); it is still
// recorded in the result.
const ALLOWED = [
  { re: /^TilesRenderer: tiles versions at 1\.1 or higher have limited support/, why: 'printed for any 3D Tiles 1.1 tileset' },
];

const result = { name, tileset: resolve(args.tileset), errorTarget, viewport: [width, height], ok: false, problems: [] };
const problems = result.problems;
let server = null, browser = null;

function finish(code) {
  mkdirSync(dirname(outPath), { recursive: true });
  writeFileSync(outPath, JSON.stringify(result, null, 2) + '\n');
  console.log(JSON.stringify(result, null, 2));
  if (server) server.kill('SIGTERM');
  process.exit(code);
}
const guard = setTimeout(() => {
  problems.push(`timed out after ${timeoutMs / 1000} s`);
  (browser ? browser.close() : Promise.resolve()).finally(() => finish(1));
}, timeoutMs);

// Contents in a tileset tree (external tilesets count as one).
function countContents(tile) {
  const own = (tile.content ? 1 : 0) + (tile.contents ? tile.contents.length : 0);
  return own + (tile.children || []).reduce((n, c) => n + countContents(c), 0);
}

// Start citylod_serve on a free loopback port.
function startServer() {
  return new Promise((res, rej) => {
    const p = spawn(args.serve, [args.tileset], { stdio: ['pipe', 'pipe', 'inherit'] });
    let out = '';
    p.on('error', rej);
    p.on('exit', code => rej(new Error(`serve_for_test exited with ${code}`)));
    p.stdout.on('data', d => {
      out += d;
      const m = out.match(/PORT (\d+)/);
      if (m) res({ proc: p, port: Number(m[1]) });
    });
  });
}

// Fraction of pixels of a PNG (8-bit RGB or RGBA, not interlaced) that differ from `bg`.
function coverage(png, bg) {
  let off = 8, w = 0, h = 0, channels = 0;
  const idat = [];
  while (off < png.length) {
    const len = png.readUInt32BE(off), type = png.toString('ascii', off + 4, off + 8);
    const data = png.subarray(off + 8, off + 8 + len);
    if (type === 'IHDR') {
      w = data.readUInt32BE(0); h = data.readUInt32BE(4);
      if (data[8] !== 8 || data[12] !== 0) throw new Error('unsupported PNG');
      channels = { 2: 3, 6: 4 }[data[9]];
      if (!channels) throw new Error(`unsupported PNG colour type ${data[9]}`);
    } else if (type === 'IDAT') idat.push(data);
    off += 12 + len;
  }
  const raw = inflateSync(Buffer.concat(idat));
  const stride = w * channels, img = Buffer.alloc(stride * h);
  for (let y = 0; y < h; y++) {
    const f = raw[y * (stride + 1)], src = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    for (let x = 0; x < stride; x++) {
      const a = x >= channels ? img[y * stride + x - channels] : 0;
      const b = y > 0 ? img[(y - 1) * stride + x] : 0;
      const c = x >= channels && y > 0 ? img[(y - 1) * stride + x - channels] : 0;
      let v = src[x];
      if (f === 1) v += a;
      else if (f === 2) v += b;
      else if (f === 3) v += (a + b) >> 1;
      else if (f === 4) { const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c); v += pa <= pb && pa <= pc ? a : pb <= pc ? b : c; }
      img[y * stride + x] = v & 255;
    }
  }
  let covered = 0;
  for (let i = 0; i < w * h; i++) {
    const p = i * channels;
    if (Math.abs(img[p] - bg[0]) + Math.abs(img[p + 1] - bg[1]) + Math.abs(img[p + 2] - bg[2]) > 12) covered++;
  }
  return covered / (w * h);
}

try {
  const s = await startServer();
  server = s.proc;
  const origin = `http://127.0.0.1:${s.port}`;
  result.origin = origin;

  browser = await chromium.launch({
    executablePath: process.env.CITYLOD_CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: ['--no-sandbox', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync', '--use-angle=swiftshader', '--enable-unsafe-swiftshader'],
  });
  const context = await browser.newContext({ viewport: { width, height } });
  const page = await context.newPage();

  const consoleMessages = [], failedRequests = [], offMachine = [];
  const tileRequests = { count: 0, bytes: 0 };
  // Nothing may leave the machine: abort (and record) any request not to our server.
  await context.route('**/*', route => {
    const url = route.request().url();
    if (url.startsWith(origin + '/') || url.startsWith('data:') || url.startsWith('blob:')) return route.continue();
    offMachine.push(url);
    return route.abort();
  });
  page.on('console', m => {
    if (m.type() === 'warning' || m.type() === 'error') consoleMessages.push({ type: m.type(), text: m.text() });
  });
  page.on('pageerror', e => consoleMessages.push({ type: 'pageerror', text: String(e) }));
  page.on('requestfailed', r => failedRequests.push({ url: r.url(), error: r.failure()?.errorText }));
  page.on('response', r => { if (r.status() >= 400) failedRequests.push({ url: r.url(), status: r.status() }); });
  const sizePromises = [];
  page.on('requestfinished', r => {
    if (!new URL(r.url()).pathname.startsWith('/tiles/')) return;
    tileRequests.count++;
    sizePromises.push(r.sizes().then(z => { tileRequests.bytes += z.responseBodySize; }, () => {}));
  });

  const query = new URLSearchParams({ tileset: '/tiles/tileset.json', errorTarget: String(errorTarget), validate: '1', controls: '0' });
  await page.goto(`${origin}/?${query}`);
  const first = await page.evaluate(() => window.citylod.ready);
  result.timeToFirstFrameMs = Math.round(first.firstFrameMs);
  result.timeline = Object.fromEntries(Object.entries(first.timeline).map(([k, v]) => [k, v === null ? null : Math.round(v)]));

  // The first view, complete at the error target.
  const initial = await page.evaluate(() => window.citylod.idle());
  result.initialView = { completeMs: Math.round(initial.now), bytes: initial.bytes, requests: initial.requests, tilesVisible: initial.tilesVisible };

  // The scripted flight; frame rate over the flight.
  const before = await page.evaluate(() => ({ frames: window.citylod.stats().frames, t: performance.now() }));
  await page.evaluate(() => window.citylod.flyTo(window.citylod.defaultPath(), 8));
  const after = await page.evaluate(() => ({ frames: window.citylod.stats().frames, t: performance.now() }));
  result.flightFps = Number(((after.frames - before.frames) * 1000 / (after.t - before.t)).toFixed(1));
  const done = await page.evaluate(() => window.citylod.idle());
  result.pathComplete = { bytes: done.bytes, requests: done.requests, tilesLoaded: done.tilesLoaded, tilesVisible: done.tilesVisible, failed: done.failed };
  // Frame rate with the camera still and nothing loading.
  await page.waitForTimeout(1500);
  result.idleFps = Number((await page.evaluate(() => window.citylod.stats().fps)).toFixed(1));

  const png = await page.screenshot({ path: shotPath });
  result.screenshot = shotPath;
  result.coverage = Number(coverage(png, BACKGROUND).toFixed(3));
  await Promise.all(sizePromises);
  result.network = { tileRequests: tileRequests.count, tileBytes: tileRequests.bytes };

  // Bounding-volume check of as many tiles as possible: everything the renderer wants at error
  // target 0 from the overview (leaves, and the ancestors it loads on the way), on top of the
  // tiles of the flight. Not part of the byte figures above.
  if (args['validate-all'] !== '0') {
    const t = Date.now();
    await page.evaluate(() => { window.citylod.tiles.errorTarget = 0; window.citylod.overview(); });
    await page.evaluate(() => window.citylod.idle());
    result.validateAll = { ms: Date.now() - t };
  }
  const contents = await page.evaluate(() => window.citylod.loadedContents());
  result.validatedContents = contents.length;
  result.totalContents = countContents(JSON.parse(readFileSync(resolve(args.tileset, 'tileset.json'), 'utf8')).root);
  result.console = consoleMessages;
  result.failedRequests = failedRequests;
  result.offMachineRequests = offMachine;
  result.tileFailures = await page.evaluate(() => window.citylod.failures);

  result.allowedConsole = consoleMessages.filter(m => ALLOWED.some(a => a.re.test(m.text)));
  let badConsole = consoleMessages.filter(m => !ALLOWED.some(a => a.re.test(m.text)));
  if (args['expect-console']) {
    const re = new RegExp(args['expect-console']);
    result.expectedConsole = badConsole.filter(m => re.test(m.text)).length;
    if (!result.expectedConsole) problems.push(`expected a console message matching /${args['expect-console']}/, saw none`);
    badConsole = badConsole.filter(m => !re.test(m.text));
  }
  if (badConsole.length) problems.push(`${badConsole.length} console warnings/errors, first: ${badConsole[0].text}`);
  if (failedRequests.length) problems.push(`${failedRequests.length} failed requests`);
  if (offMachine.length) problems.push(`${offMachine.length} requests off the machine`);
  if (result.tileFailures.length || done.failed) problems.push('tiles failed to load');
  if (!(result.coverage >= 0.05)) problems.push(`screenshot nearly empty: ${result.coverage} of pixels covered`);
  if (!(done.requests > 0 && done.bytes > 0)) problems.push('no tile content was fetched');
  result.ok = problems.length === 0;
  clearTimeout(guard);
  await browser.close();
  finish(result.ok ? 0 : 1);
} catch (e) {
  problems.push(String(e && e.stack || e));
  clearTimeout(guard);
  if (browser) await browser.close().catch(() => {});
  finish(1);
}
