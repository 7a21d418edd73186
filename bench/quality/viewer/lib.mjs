// Shared code of the viewer fidelity benchmark (viewer_bench.mjs) and its determinism test
// (tests/viewer/viewer_bench_determinism.mjs): a loopback static server, headless Debian chromium
// through playwright-core with the launch flags of tests/viewer/browser_test.mjs (WebGL through
// SwiftShader), one cold-start render per call (fresh browser context: no cache, new page, new
// WebGL context), image metrics (PSNR over the union of both pictures' coverage, SSIM on luma) and
// a PNG writer.
import { createReadStream, statSync } from 'node:fs';
import { createServer } from 'node:http';
import { extname, join, normalize, resolve, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { deflateSync } from 'node:zlib';
import { chromium } from 'playwright-core';

export const ROOT = resolve(dirname(fileURLToPath(import.meta.url)), '../../..');
export const PAGE = '/bench/quality/viewer/render.html';
export const BACKGROUND = [0x1d, 0x21, 0x26];  // the viewer's clear colour

const TYPES = {
  '.html': 'text/html', '.js': 'text/javascript', '.mjs': 'text/javascript', '.json': 'application/json',
  '.wasm': 'application/wasm', '.glb': 'model/gltf-binary', '.b3dm': 'application/octet-stream',
  '.png': 'image/png', '.jpg': 'image/jpeg', '.webp': 'image/webp', '.svg': 'image/svg+xml',
};

// A static server on 127.0.0.1 (a free port): ROOT at '/', and each mounts[name] folder at
// '/t/<name>/'. No compression, so response body sizes are file sizes.
export function startServer(mounts = {}) {
  const server = createServer((req, res) => {
    let path = decodeURIComponent(new URL(req.url, 'http://x').pathname);
    let base = ROOT;
    const m = path.match(/^\/t\/([^/]+)(\/.*)$/);
    if (m) {
      if (!(m[1] in mounts)) { res.writeHead(404).end(); return; }
      base = mounts[m[1]]; path = m[2];
    }
    const file = normalize(join(base, path));
    if (!file.startsWith(base)) { res.writeHead(403).end(); return; }
    let st;
    try { st = statSync(file); } catch { res.writeHead(404).end(); return; }
    if (!st.isFile()) { res.writeHead(404).end(); return; }
    res.writeHead(200, {
      'Content-Type': TYPES[extname(file)] || 'application/octet-stream', 'Content-Length': st.size,
      'Cache-Control': 'no-store',
    });
    createReadStream(file).pipe(res);
  });
  return new Promise((res, rej) => {
    server.on('error', rej);
    server.listen(0, '127.0.0.1', () => res({ server, origin: `http://127.0.0.1:${server.address().port}` }));
  });
}

export function launchBrowser() {
  return chromium.launch({
    executablePath: process.env.CITYLOD_CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: ['--no-sandbox', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync', '--use-angle=swiftshader', '--enable-unsafe-swiftshader'],
  });
}

// One cold-start render. cfg: see render.js (tileset is a URL path on the server, e.g.
// '/t/cc_L19/tileset.json'). Returns render.js's result plus { bytes, requests, offMachine,
// failedRequests, console, wallMs } with bytes = sum of response body sizes of the tileset's
// requests (tileset.json, .glb, .b3dm: every request under the tileset's folder).
export async function renderView(browser, origin, cfg) {
  const t0 = Date.now();
  const context = await browser.newContext({ viewport: { width: cfg.width, height: cfg.height }, deviceScaleFactor: 1 });
  try {
    const offMachine = [], failedRequests = [], consoleMsgs = [];
    await context.route('**/*', route => {
      const url = route.request().url();
      if (url.startsWith(origin + '/') || url.startsWith('data:') || url.startsWith('blob:')) return route.continue();
      offMachine.push(url);
      return route.abort();
    });
    await context.addInitScript(c => { window.BENCH_CONFIG = c; }, cfg);
    const page = await context.newPage();
    const prefix = cfg.tileset.slice(0, cfg.tileset.lastIndexOf('/') + 1);
    const sizes = [];
    let requests = 0;
    page.on('requestfinished', r => {
      const p = new URL(r.url()).pathname;
      if (!p.startsWith(prefix) || !/\.(json|glb|b3dm)$/.test(p)) return;
      requests++;
      sizes.push(r.sizes().then(z => z.responseBodySize, () => NaN));
    });
    let done = false;  // failures after the result are the context closing, recorded apart
    const late = [];
    page.on('requestfailed', r => (done ? late : failedRequests).push({ url: r.url(), error: r.failure()?.errorText }));
    page.on('response', r => { if (r.status() >= 400) (done ? late : failedRequests).push({ url: r.url(), status: r.status() }); });
    page.on('console', m => { if (m.type() === 'warning' || m.type() === 'error') consoleMsgs.push(`${m.type()}: ${m.text()}`); });
    page.on('pageerror', e => consoleMsgs.push(`pageerror: ${e}`));
    await page.goto(origin + PAGE);
    const result = await page.evaluate(() => window.bench.result);
    done = true;
    const bytes = (await Promise.all(sizes)).reduce((a, b) => a + b, 0);
    return { ...result, bytes, requests, offMachine, failedRequests, lateFailedRequests: late, console: consoleMsgs, wallMs: Date.now() - t0 };
  } finally {
    await context.close();
  }
}

// A render result as an image: Float32 RGB (0..255, uncovered pixels = the viewer's clear colour,
// supersampled pixels = mean of their samples with uncovered samples as the clear colour) and a
// coverage mask (1 spp: alpha > 0; supersampled: any sample covered).
export function toImage(r) {
  const buf = Buffer.from(r.pixels, 'base64');
  const n = r.width * r.height;
  const rgb = new Float32Array(n * 3), cov = new Uint8Array(n);
  if (r.format === 'rgba8') {
    for (let i = 0; i < n; i++) {
      const covered = buf[i * 4 + 3] > 0;
      cov[i] = covered ? 1 : 0;
      for (let c = 0; c < 3; c++) rgb[i * 3 + c] = covered ? buf[i * 4 + c] : BACKGROUND[c];
    }
  } else {
    const sums = new Uint16Array(buf.buffer, buf.byteOffset, n * 4);
    const S2 = r.supersample * r.supersample;
    for (let i = 0; i < n; i++) {
      const a = sums[i * 4 + 3] / 255;  // covered samples (alpha is 0 or 255 per sample)
      cov[i] = a > 0 ? 1 : 0;
      for (let c = 0; c < 3; c++) rgb[i * 3 + c] = (sums[i * 4 + c] + (S2 - a) * BACKGROUND[c]) / S2;
    }
  }
  return { width: r.width, height: r.height, rgb, cov };
}

export function coverage(img) {
  let k = 0;
  for (let i = 0; i < img.cov.length; i++) k += img.cov[i];
  return k / img.cov.length;
}

// Mean squared error over RGB (8-bit units) over the union of both coverages; missing geometry
// counts as error (it is compared with the clear colour). Returns { mse, union (pixels) }.
export function mseUnion(a, b) {
  let s = 0, n = 0;
  for (let i = 0; i < a.cov.length; i++) {
    if (!a.cov[i] && !b.cov[i]) continue;
    n++;
    for (let c = 0; c < 3; c++) { const d = a.rgb[i * 3 + c] - b.rgb[i * 3 + c]; s += d * d; }
  }
  return { mse: n ? s / (3 * n) : 0, union: n };
}

export function psnr(mse) { return mse > 0 ? 10 * Math.log10(255 * 255 / mse) : Infinity; }

// SSIM on luma (BT.601: 0.299 R + 0.587 G + 0.114 B, 0..255), Gaussian window 11x11 with
// sigma 1.5 (Wang et al. 2004), C1 = (0.01*255)^2, C2 = (0.03*255)^2, windows truncated and
// renormalized at the image border; the SSIM map is averaged over the union of both coverages.
export function ssimUnion(a, b) {
  const W = a.width, H = a.height, n = W * H;
  const g = [];
  let gs = 0;
  for (let k = -5; k <= 5; k++) { const v = Math.exp(-k * k / (2 * 1.5 * 1.5)); g.push(v); gs += v; }
  for (let k = 0; k < 11; k++) g[k] /= gs;
  const x = new Float32Array(n), y = new Float32Array(n);
  for (let i = 0; i < n; i++) {
    x[i] = 0.299 * a.rgb[i * 3] + 0.587 * a.rgb[i * 3 + 1] + 0.114 * a.rgb[i * 3 + 2];
    y[i] = 0.299 * b.rgb[i * 3] + 0.587 * b.rgb[i * 3 + 1] + 0.114 * b.rgb[i * 3 + 2];
  }
  const maps = [x, y, new Float32Array(n), new Float32Array(n), new Float32Array(n)];
  for (let i = 0; i < n; i++) { maps[2][i] = x[i] * x[i]; maps[3][i] = y[i] * y[i]; maps[4][i] = x[i] * y[i]; }
  const tmp = new Float32Array(n);
  const blur = src => {
    const dst = new Float32Array(n);
    for (let r = 0; r < H; r++) {
      for (let c = 0; c < W; c++) {
        let s = 0, w = 0;
        for (let k = -5; k <= 5; k++) { const cc = c + k; if (cc < 0 || cc >= W) continue; s += g[k + 5] * src[r * W + cc]; w += g[k + 5]; }
        tmp[r * W + c] = s / w;
      }
    }
    for (let r = 0; r < H; r++) {
      for (let c = 0; c < W; c++) {
        let s = 0, w = 0;
        for (let k = -5; k <= 5; k++) { const rr = r + k; if (rr < 0 || rr >= H) continue; s += g[k + 5] * tmp[rr * W + c]; w += g[k + 5]; }
        dst[r * W + c] = s / w;
      }
    }
    return dst;
  };
  const [mx, my, mxx, myy, mxy] = maps.map(blur);
  const C1 = (0.01 * 255) ** 2, C2 = (0.03 * 255) ** 2;
  let s = 0, k = 0;
  for (let i = 0; i < n; i++) {
    if (!a.cov[i] && !b.cov[i]) continue;
    const vx = mxx[i] - mx[i] * mx[i], vy = myy[i] - my[i] * my[i], cxy = mxy[i] - mx[i] * my[i];
    s += ((2 * mx[i] * my[i] + C1) * (2 * cxy + C2)) / ((mx[i] * mx[i] + my[i] * my[i] + C1) * (vx + vy + C2));
    k++;
  }
  return k ? s / k : 1;
}

// Pixel-identical? (raw render results of the same format)
export function identical(r1, r2) {
  return r1.format === r2.format && r1.width === r2.width && r1.height === r2.height && r1.pixels === r2.pixels;
}

// PNG (8-bit RGB) of an image from toImage.
const CRC = (() => {
  const t = new Int32Array(256);
  for (let n = 0; n < 256; n++) { let c = n; for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1; t[n] = c; }
  return t;
})();
function crc32(buf) {
  let c = -1;
  for (let i = 0; i < buf.length; i++) c = CRC[(c ^ buf[i]) & 255] ^ (c >>> 8);
  return (c ^ -1) >>> 0;
}
function chunk(type, data) {
  const out = Buffer.alloc(12 + data.length);
  out.writeUInt32BE(data.length, 0);
  out.write(type, 4, 'ascii');
  data.copy(out, 8);
  out.writeUInt32BE(crc32(out.subarray(4, 8 + data.length)), 8 + data.length);
  return out;
}
export function encodePng(img) {
  const { width: W, height: H, rgb } = img;
  const raw = Buffer.alloc((W * 3 + 1) * H);
  for (let y = 0; y < H; y++) {
    raw[y * (W * 3 + 1)] = 0;
    for (let x = 0; x < W * 3; x++) raw[y * (W * 3 + 1) + 1 + x] = Math.max(0, Math.min(255, Math.round(rgb[y * W * 3 + x])));
  }
  const ihdr = Buffer.alloc(13);
  ihdr.writeUInt32BE(W, 0); ihdr.writeUInt32BE(H, 4);
  ihdr[8] = 8; ihdr[9] = 2; ihdr[10] = 0; ihdr[11] = 0; ihdr[12] = 0;
  return Buffer.concat([Buffer.from([137, 80, 78, 71, 13, 10, 26, 10]), chunk('IHDR', ihdr),
    chunk('IDAT', deflateSync(raw, { level: 6 })), chunk('IEND', Buffer.alloc(0))]);
}

// The views of one production, in the scene frame of a probe (render.js with pose null): look-at
// point = the root box's centre, horizontal diagonal D = 2 |(a1, a2)| over the box's two most
// horizontal half axes; per distance factor f (distance f*D from the centre) one nadir view (north
// up) and one oblique per azimuth at `elevation` degrees.
export function makeViews(probe, { factors = [0.6, 1.5, 4], azimuths = 8, elevation = 40 } = {}) {
  const P = probe.corners;
  const centre = [0, 1, 2].map(c => P.reduce((s, p) => s + p[c], 0) / 8);
  // corners i = bits (x, y, z) of the box: half axes from corner 0 to corners 1, 2, 4
  const axes = [1, 2, 4].map(i => [0, 1, 2].map(c => (P[i][c] - P[0][c]) / 2));
  axes.sort((u, v) => Math.abs(u[1]) / Math.hypot(...u) - Math.abs(v[1]) / Math.hypot(...v));
  const diag = 2 * Math.hypot(Math.hypot(...axes[0]), Math.hypot(...axes[1]));
  const views = [];
  for (const f of factors) {
    const d = f * diag;
    views.push({ name: `d${f}_nadir`, factor: f, distance: d, az: null, el: 90,
      pose: { position: [centre[0], centre[1] + d, centre[2]], target: centre, up: [0, 0, -1] } });
    for (let k = 0; k < azimuths; k++) {
      const az = k * 360 / azimuths, a = az * Math.PI / 180, e = elevation * Math.PI / 180;
      const dir = [Math.cos(e) * Math.sin(a), Math.sin(e), Math.cos(e) * Math.cos(a)];
      views.push({ name: `d${f}_az${az}`, factor: f, distance: d, az, el: elevation,
        pose: { position: centre.map((c, i) => c + d * dir[i]), target: centre, up: [0, 1, 0] } });
    }
  }
  return { centre, diagonal: diag, views };
}
