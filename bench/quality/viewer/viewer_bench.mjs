// Viewer fidelity benchmark (issue 19): what a user sees in a browser, measured. Renders tilesets
// with the project's browser stack (three.js + 3d-tiles-renderer in headless Debian chromium,
// WebGL through SwiftShader; render.html / render.js set up like tools/viewer/main.js), one cold
// start per view, and scores every render against a supersampled, anisotropically filtered,
// double-sided render of the input's finest level. See bench/quality/README.md ("Viewer
// fidelity") and run.sh, which runs the whole benchmark.
//
//   node viewer_bench.mjs flatten CC_DIR
//       CC_DIR = `citylod convert` output (ContextCapture's pyramid as 3D Tiles): writes
//       CC_DIR/tileset_L<n>.json per level, each flat (one root without content, with the
//       converted root's transform and box; every node of level n as a direct child with
//       geometricError 0, so all of them load); prints the levels
//   node viewer_bench.mjs leaves TILESET.json OUT_DIR
//       a 3D Tiles pyramid's leaves (tiles with content and none below, any depth) as one flat
//       tileset OUT_DIR/tileset.json, the contents linked into OUT_DIR: the reference for an
//       input that is 3D Tiles (the Mars set)
//   node viewer_bench.mjs bench --out DIR --ref TILESET.json --anchor NAME=TILESET.json ...
//       --cand NAME=TILESET.json[@ET,ET,...] ... [--width 1280 --height 720 --supersample 4
//       --factors 0.6,1.5,4 --azimuths 8 --elevation 40 --results FILE.md --plot FILE.png
//       --title TEXT --commands TEXT --quick 1 --png 0|1 --reuse DIR
//       --ref-label TEXT --anchor-label TEXT (what the reference and the anchors are, for the table
//       and the plot; production5's ContextCapture L19 and L14..L19 when not given)]
//       renders the reference (--ref, supersampled S x S, anisotropy 16, double-sided, cache
//       unlimited), the anchors (1 sample per pixel, double-sided, errorTarget 16) and each
//       candidate at each error target (default 16; 1 sample per pixel, materials as the file
//       says, the library's defaults) from every view, scores them, writes DIR/scores.json,
//       DIR/png/<run>/<view>.png, DIR/reference.bin, the markdown table and the plot; --reuse DIR
//       takes the reference and the anchors from an earlier run into DIR (scores.json,
//       reference.bin) and renders only the candidates
//   node viewer_bench.mjs report --out DIR [--results FILE.md --plot FILE.png ...]
//       the table and the plot again from DIR/scores.json
//   node viewer_bench.mjs selfcheck --tileset TILESET.json [--views 2] [--out RESULT.json]
//       determinism: renders the first --views views (candidate settings: 1 sample per pixel),
//       plus the first one with the reference's settings, twice each, each a cold start; fails
//       (exit 1) unless every pair is pixel-identical and covers some pixels
import { mkdirSync, readFileSync, statSync, symlinkSync, writeFileSync } from 'node:fs';
import { basename, dirname, join, resolve } from 'node:path';
import { execSync } from 'node:child_process';
import {
  ROOT, coverage, encodePng, identical, launchBrowser, makeViews, mseUnion, psnr, renderView, ssimUnion, startServer, toImage,
} from './lib.mjs';

const argv = process.argv.slice(2);
const cmd = argv[0];
const opts = {}, multi = { anchor: [], cand: [] };
for (let i = 1; i < argv.length; i++) {
  if (!argv[i].startsWith('--')) continue;
  const k = argv[i].slice(2), v = argv[i + 1];
  if (k in multi) multi[k].push(v); else opts[k] = v;
  i++;
}
const num = (k, d) => (opts[k] === undefined ? d : Number(opts[k]));
const list = (k, d) => (opts[k] === undefined ? d : opts[k].split(',').map(Number));

// ---------------------------------------------------------------------------------------------
// One root without content, with `ts`'s root transform and box, always refined, `kids` its
// children (each with geometricError 0, so all of them load).
function flatTileset(ts, kids, generator) {
  return {
    asset: { ...ts.asset, generator },
    geometricError: 1e6,
    root: {
      boundingVolume: ts.root.boundingVolume,
      ...(ts.root.transform ? { transform: ts.root.transform } : {}),
      geometricError: 1e6,  // always refined: its children are what is drawn
      refine: 'REPLACE',
      children: kids,
    },
  };
}

function flatten(ccDir) {
  const ts = JSON.parse(readFileSync(join(ccDir, 'tileset.json'), 'utf8'));
  // level = depth + offset, the offset from the content URIs that name their level (_L<n>_)
  const byDepth = new Map();
  let offset = null;
  (function walk(n, d) {
    const uri = n.content?.uri ?? n.content?.url;
    if (uri) {
      if (!byDepth.has(d)) byDepth.set(d, []);
      byDepth.get(d).push({ boundingVolume: n.boundingVolume, geometricError: 0, content: { uri } });
      const m = uri.match(/_L(\d+)_/);
      if (m) {
        const o = Number(m[1]) - d;
        if (offset !== null && o !== offset) throw new Error(`${uri}: level ${m[1]} at depth ${d} breaks level = depth + ${offset}`);
        offset = o;
      }
    }
    for (const c of n.children || []) walk(c, d + 1);
  })(ts.root, 0);
  if (offset === null) throw new Error('no content URI names its level (_L<n>_)');
  const levels = [];
  for (const [d, kids] of [...byDepth].sort((a, b) => a[0] - b[0])) {
    const level = d + offset;
    const flat = flatTileset(ts, kids, `bench/quality/viewer flatten of ${ts.asset?.generator ?? 'a tileset'}: level L${level} only`);
    const file = join(ccDir, `tileset_L${level}.json`);
    writeFileSync(file, JSON.stringify(flat, null, 1) + '\n');
    const bytes = kids.reduce((s, k) => s + statSync(join(ccDir, k.content.uri)).size, 0);
    levels.push({ level: `L${level}`, depth: d, nodes: kids.length, contentBytes: bytes, file });
    console.log(`L${level}: depth ${d}, ${kids.length} nodes, ${(bytes / 1e6).toFixed(2)} MB of content -> ${file}`);
  }
  return levels;
}

// ---------------------------------------------------------------------------------------------
// A reference for an input that is a 3D Tiles pyramid (the Mars set): its leaves (tiles with
// content and no content below them, at any depth: a truncated pyramid has leaves on two levels)
// as one flat tileset in OUT_DIR, the contents linked (the server mounts one folder per tileset).
function leaves(tilesetPath, outDir) {
  const ts = JSON.parse(readFileSync(tilesetPath, 'utf8'));
  const srcDir = dirname(resolve(tilesetPath));
  mkdirSync(outDir, { recursive: true });
  const kids = [];
  (function walk(n, inherited) {
    if (n.transform && n.transform.some((v, i) => v !== (i % 5 === 0 ? 1 : 0)))
      throw new Error(`${tilesetPath}: a tile below the root has a transform (not supported here)`);
    const uri = n.content?.uri ?? n.content?.url;
    if (uri?.endsWith('.json')) throw new Error(`${tilesetPath}: external tileset ${uri} (not supported here)`);
    let below = false;
    for (const c of n.children || []) below = walk(c) || below;
    if (uri && !below) kids.push({ boundingVolume: n.boundingVolume, geometricError: 0, content: { uri } });
    return below || !!uri;
  })({ ...ts.root, transform: undefined });
  let bytes = 0;
  for (const k of kids) {
    const target = resolve(srcDir, k.content.uri), link = join(outDir, k.content.uri);
    mkdirSync(dirname(link), { recursive: true });
    try { symlinkSync(target, link); } catch (e) { if (e.code !== 'EEXIST') throw e; }
    bytes += statSync(target).size;
  }
  const flat = flatTileset(ts, kids, `bench/quality/viewer leaves of ${tilesetPath}`);
  writeFileSync(join(outDir, 'tileset.json'), JSON.stringify(flat, null, 1) + '\n');
  console.log(`${kids.length} leaves, ${(bytes / 1e6).toFixed(2)} MB of content -> ${join(outDir, 'tileset.json')}`);
}

// ---------------------------------------------------------------------------------------------
// Server mounts: each tileset's folder at /t/<mount>/.
function mountsFor(paths) {
  const mounts = {}, urls = [];
  for (const p of paths) {
    const dir = dirname(resolve(p));
    let name = Object.keys(mounts).find(k => mounts[k] === dir);
    if (!name) { name = `m${Object.keys(mounts).length}`; mounts[name] = dir; }
    urls.push(`/t/${name}/${basename(p)}`);
  }
  return { mounts, urls };
}

const SETTINGS = {
  // what a viewer draws: the library's defaults, 1 sample per pixel, materials as the file says
  candidate: { supersample: 1, anisotropy: null, doubleSided: false, cacheBytes: null },
  // ContextCapture's levels: the same, but double-sided like the source viewer (OSG) draws them,
  // and the LRU cache unlimited (a flat level loads every node at once: L19's textures alone
  // exceed the default 0.4 GB estimate, and the refused tiles would be holes)
  anchor: { supersample: 1, anisotropy: null, doubleSided: true, cacheBytes: 1e12 },
  // the reference: supersampled, anisotropy 16, double-sided, cache unlimited
  reference: { supersample: 4, anisotropy: 16, doubleSided: true, cacheBytes: 1e12 },
};

function frameOf(probe) {
  return probe.geo ? { lat: probe.geo.lat, lon: probe.geo.lon, height: probe.geo.height } : { center: probe.center };
}

async function probeFrame(browser, origin, url, W, H) {
  const p = await renderView(browser, origin, { tileset: url, width: W, height: H });
  if (!p.ok) throw new Error(`probe of ${url} failed: ${p.error}`);
  return p.probe;
}

function distinct(msgs) {
  const m = new Map();
  for (const s of msgs) m.set(s, (m.get(s) || 0) + 1);
  return [...m].map(([text, count]) => ({ text, count }));
}

function gitCommit() {
  try { return execSync(`git -C ${JSON.stringify(ROOT)} log -1 --format=%h`, { encoding: 'utf8' }).trim(); } catch { return '?'; }
}

// ---------------------------------------------------------------------------------------------
async function bench() {
  const out = resolve(opts.out || 'out/viewer-bench');
  mkdirSync(out, { recursive: true });
  const W = num('width', 1280), H = num('height', 720), S = num('supersample', 4);
  const savePng = opts.png !== '0';
  if (!opts.ref) throw new Error('--ref TILESET.json needed');
  const anchors = multi.anchor.map(a => { const [name, path] = a.split('='); return { name, path, kind: 'anchor', errorTarget: 16 }; });
  const cands = [];
  for (const c of multi.cand) {
    const [name, rest] = c.split('=');
    const [path, ets] = rest.split('@');
    for (const et of (ets ? ets.split(',').map(Number) : [16])) cands.push({ name: `${name}@${et}`, base: name, path, kind: 'candidate', errorTarget: et });
  }
  const all = [{ name: 'reference', path: opts.ref, kind: 'reference', errorTarget: 16 }, ...anchors, ...cands];
  const { mounts, urls } = mountsFor(all.map(r => r.path));
  all.forEach((r, i) => { r.url = urls[i]; });
  const { server, origin } = await startServer(mounts);
  const browser = await launchBrowser();
  const t0 = Date.now();
  try {
    const probe = await probeFrame(browser, origin, all[0].url, W, H);
    const frame = frameOf(probe);
    const vs = makeViews(probe, { factors: list('factors', [0.6, 1.5, 4]), azimuths: num('azimuths', 8), elevation: num('elevation', 40) });
    let views = vs.views;
    if (opts.quick === '1') views = views.filter((v, i) => v.az === null || v.az === 45);  // nadir + one oblique per distance
    const near = num('near', vs.diagonal / 20), far = num('far', vs.diagonal * 20);
    console.log(`frame: ${JSON.stringify(frame)}, horizontal diagonal ${vs.diagonal.toFixed(1)} m, ${views.length} views, near ${near.toFixed(1)} far ${far.toFixed(0)}`);
    const base = { width: W, height: H, fov: 60, near, far, frame };
    const scores = {
      meta: {
        date: new Date().toISOString(), width: W, height: H, supersample: S, fov: 60, near, far, frame,
        diagonal: vs.diagonal, centre: vs.centre, elevation: num('elevation', 40), azimuths: num('azimuths', 8),
        factors: list('factors', [0.6, 1.5, 4]), quick: opts.quick === '1', commit: gitCommit(), commands: opts.commands || null, title: opts.title || null,
        refLabel: opts['ref-label'] || null, anchorLabel: opts['anchor-label'] || null,
      },
      views: views.map(v => ({ name: v.name, factor: v.factor, distance: v.distance, az: v.az, el: v.el, pose: v.pose })),
      runs: [],
    };
    const refImgs = [];
    // --reuse DIR: the reference and the anchors of an earlier `bench` into DIR (same views,
    // same sizes) are taken from its scores.json and reference.bin instead of rendered again.
    let todo = all;
    if (opts.reuse) {
      const prev = JSON.parse(readFileSync(join(resolve(opts.reuse), 'scores.json'), 'utf8'));
      if (JSON.stringify(prev.views.map(v => v.pose)) !== JSON.stringify(scores.views.map(v => v.pose)) ||
          prev.meta.width !== W || prev.meta.height !== H || prev.meta.supersample !== S)
        throw new Error(`--reuse ${opts.reuse}: its views or image size differ from this run's`);
      const bin = readFileSync(join(resolve(opts.reuse), 'reference.bin'));
      const n = W * H;
      for (let i = 0, off = 0; i < views.length; i++) {
        const rgb = new Float32Array(n * 3), cov = new Uint8Array(n);
        Buffer.from(rgb.buffer).set(bin.subarray(off, off + 12 * n)); off += 12 * n;
        cov.set(bin.subarray(off, off + n)); off += n;
        refImgs.push({ width: W, height: H, rgb, cov });
      }
      for (const r of prev.runs) if (r.kind !== 'candidate') scores.runs.push(r);
      todo = all.filter(r => r.kind === 'candidate');
      console.log(`reference and ${scores.runs.length - 1} anchors reused from ${opts.reuse}`);
    }
    for (const run of todo) {
      const settings = { ...SETTINGS[run.kind] };
      if (run.kind === 'reference') settings.supersample = S;
      const rec = { name: run.name, base: run.base || run.name, kind: run.kind, tileset: resolve(run.path), errorTarget: run.errorTarget, settings, views: [] };
      const tr = Date.now();
      for (let i = 0; i < views.length; i++) {
        const v = views[i];
        const r = await renderView(browser, origin, { ...base, ...settings, tileset: run.url, errorTarget: run.errorTarget, pose: v.pose });
        if (!r.ok) throw new Error(`${run.name} ${v.name}: ${r.error}`);
        const img = toImage(r);
        const pv = {
          view: v.name, factor: v.factor, bytes: r.bytes, requests: r.requests, coverage: coverage(img),
          msToIdle: Math.round(r.msToIdle), wallMs: r.wallMs, visible: r.stats.visible, loaded: r.stats.loaded,
          refused: r.stats.refused, failed: r.stats.failed, failures: r.failures, failedRequests: r.failedRequests,
          lateFailedRequests: r.lateFailedRequests, offMachine: r.offMachine, maxAnisotropy: r.maxAnisotropy, cacheBytesUsed: r.cacheBytesUsed,
          console: r.console,
        };
        if (run.kind === 'reference') {
          refImgs.push(img);
        } else {
          const ref = refImgs[i];
          const e = mseUnion(img, ref);
          pv.mse = e.mse; pv.union = e.union; pv.psnr = psnr(e.mse); pv.ssim = ssimUnion(img, ref);
        }
        if (savePng) {
          mkdirSync(join(out, 'png', run.name), { recursive: true });
          writeFileSync(join(out, 'png', run.name, `${v.name}.png`), encodePng(img));
        }
        rec.views.push(pv);
        console.log(`${run.name} ${v.name}: ${(r.bytes / 1e6).toFixed(2)} MB in ${r.requests} requests, idle after ${Math.round(r.msToIdle)} ms` +
          (pv.psnr !== undefined ? `, PSNR ${pv.psnr.toFixed(2)} dB, SSIM ${pv.ssim.toFixed(4)}` : '') +
          `, coverage ${pv.coverage.toFixed(4)}` + (pv.refused ? `, REFUSED ${pv.refused}` : ''));
      }
      if (run.kind === 'reference')  // for --reuse: float RGB (12 bytes a pixel) then coverage, per view
        writeFileSync(join(out, 'reference.bin'), Buffer.concat(refImgs.flatMap(im => [Buffer.from(im.rgb.buffer), Buffer.from(im.cov)])));
      rec.seconds = (Date.now() - tr) / 1000;
      scores.runs.push(rec);
      scores.meta.seconds = (Date.now() - t0) / 1000;
      writeFileSync(join(out, 'scores.json'), JSON.stringify(scores, null, 1) + '\n');
    }
  } finally {
    await browser.close();
    server.close();
  }
  await report(out);
}

// ---------------------------------------------------------------------------------------------
// Aggregates per distance factor: mean bytes per view, PSNR of the mean MSE over the views, mean
// SSIM; margin of a candidate = its PSNR minus CC's PSNR interpolated at its bytes.
function aggregate(scores) {
  const factors = scores.meta.factors;
  const rows = [];
  for (const run of scores.runs) {
    if (run.kind === 'reference') continue;
    const per = {};
    for (const f of factors) {
      const vs = run.views.filter(v => v.factor === f);
      if (!vs.length) continue;
      const mean = k => vs.reduce((s, v) => s + v[k], 0) / vs.length;
      per[f] = {
        bytes: mean('bytes'), requests: mean('requests'), mse: mean('mse'), psnr: psnr(mean('mse')), ssim: mean('ssim'),
        coverage: mean('coverage'), refused: vs.reduce((s, v) => s + (v.refused > 0 ? 1 : 0), 0), views: vs.length,
      };
    }
    rows.push({ name: run.name, base: run.base, kind: run.kind, errorTarget: run.errorTarget, per });
  }
  // CC's curve per distance, sorted by bytes; interpolation in log(bytes), flat outside
  const anchors = rows.filter(r => r.kind === 'anchor');
  for (const r of rows) {
    if (r.kind !== 'candidate') continue;
    for (const f of factors) {
      const c = r.per[f];
      if (!c) continue;
      const curve = anchors.filter(a => a.per[f]).map(a => ({ name: a.name, bytes: a.per[f].bytes, psnr: a.per[f].psnr })).sort((a, b) => a.bytes - b.bytes);
      if (!curve.length) continue;
      let cc, how;
      if (c.bytes <= curve[0].bytes) { cc = curve[0].psnr; how = `below ${curve[0].name}: flat`; }
      else if (c.bytes >= curve[curve.length - 1].bytes) { cc = curve[curve.length - 1].psnr; how = `above ${curve[curve.length - 1].name}: flat`; }
      else {
        let k = 0;
        while (curve[k + 1].bytes < c.bytes) k++;
        const lo = curve[k], hi = curve[k + 1];
        const t = (Math.log(c.bytes) - Math.log(lo.bytes)) / (Math.log(hi.bytes) - Math.log(lo.bytes));
        cc = lo.psnr + t * (hi.psnr - lo.psnr);
        how = `${lo.name}..${hi.name}`;
      }
      c.ccPsnr = cc; c.margin = c.psnr - cc; c.marginHow = how;
    }
  }
  return rows;
}

function svgPlot(scores, rows) {
  const factors = scores.meta.factors;
  const PW = 420, PH = 360, M = { l: 58, r: 14, t: 34, b: 46 }, GAP = 18;
  const width = factors.length * (PW + GAP) + 20, height = PH + 110;
  const cands = [...new Set(rows.filter(r => r.kind === 'candidate').map(r => r.base))];
  const colours = ['#d62728', '#1f77b4', '#2ca02c', '#9467bd', '#ff7f0e', '#8c564b'];
  const shapes = { 8: 'tri', 16: 'circle', 32: 'square' };
  const esc = s => String(s).replace(/&/g, '&amp;').replace(/</g, '&lt;');
  let svg = `<svg xmlns="http://www.w3.org/2000/svg" width="${width}" height="${height}" font-family="DejaVu Sans, sans-serif" font-size="12">`;
  svg += `<rect width="100%" height="100%" fill="white"/>`;
  svg += `<text x="${width / 2}" y="20" text-anchor="middle" font-size="15">${esc(scores.meta.title || 'Viewer fidelity')}: PSNR (vs ${esc(labels(scores.meta).refShort)}, ${scores.meta.supersample}x${scores.meta.supersample} supersampled) against MB fetched per view, cold start</text>`;
  const marker = (x, y, et, col) => {
    const s = shapes[et] || 'diamond';
    if (s === 'circle') return `<circle cx="${x}" cy="${y}" r="5" fill="${col}" stroke="black" stroke-width="0.6"/>`;
    if (s === 'square') return `<rect x="${x - 4.5}" y="${y - 4.5}" width="9" height="9" fill="${col}" stroke="black" stroke-width="0.6"/>`;
    if (s === 'tri') return `<path d="M${x} ${y - 6} L${x + 5.5} ${y + 4} L${x - 5.5} ${y + 4} Z" fill="${col}" stroke="black" stroke-width="0.6"/>`;
    return `<path d="M${x} ${y - 6} L${x + 6} ${y} L${x} ${y + 6} L${x - 6} ${y} Z" fill="${col}" stroke="black" stroke-width="0.6"/>`;
  };
  factors.forEach((f, pi) => {
    const ox = 10 + pi * (PW + GAP), oy = 30;
    const pts = rows.filter(r => r.per[f]).map(r => ({ r, x: r.per[f].bytes / 1e6, y: r.per[f].psnr }));
    const xs = pts.map(p => p.x), ys = pts.map(p => p.y).filter(Number.isFinite);
    let x0 = Math.log10(Math.min(...xs)), x1 = Math.log10(Math.max(...xs));
    const padx = Math.max(0.08, (x1 - x0) * 0.08); x0 -= padx; x1 += padx;
    let y0 = Math.floor(Math.min(...ys) - 0.5), y1 = Math.ceil(Math.max(...ys) + 0.5);
    const X = x => ox + M.l + (Math.log10(x) - x0) / (x1 - x0) * (PW - M.l - M.r);
    const Y = y => oy + M.t + (y1 - y) / (y1 - y0) * (PH - M.t - M.b);
    const v0 = scores.views.find(v => v.factor === f);
    svg += `<text x="${ox + PW / 2}" y="${oy + 20}" text-anchor="middle" font-size="13">distance ${f} x diagonal (${v0 ? v0.distance.toFixed(0) : '?'} m)</text>`;
    svg += `<rect x="${ox + M.l}" y="${oy + M.t}" width="${PW - M.l - M.r}" height="${PH - M.t - M.b}" fill="none" stroke="#444"/>`;
    // x ticks: 1-2-5 per decade within range
    for (let e = Math.floor(x0); e <= Math.ceil(x1); e++) {
      for (const m of [1, 2, 5]) {
        const x = m * 10 ** e;
        if (Math.log10(x) < x0 || Math.log10(x) > x1) continue;
        const px = X(x);
        svg += `<line x1="${px}" x2="${px}" y1="${oy + M.t}" y2="${oy + PH - M.b}" stroke="#ddd"/>`;
        svg += `<text x="${px}" y="${oy + PH - M.b + 15}" text-anchor="middle">${x >= 1 ? x : x.toPrecision(1)}</text>`;
      }
    }
    const ystep = (y1 - y0) > 12 ? 2 : 1;
    for (let y = y0; y <= y1; y += ystep) {
      const py = Y(y);
      svg += `<line x1="${ox + M.l}" x2="${ox + PW - M.r}" y1="${py}" y2="${py}" stroke="#ddd"/>`;
      svg += `<text x="${ox + M.l - 6}" y="${py + 4}" text-anchor="end">${y}</text>`;
    }
    svg += `<text x="${ox + M.l + (PW - M.l - M.r) / 2}" y="${oy + PH - 8}" text-anchor="middle">MB fetched per view (log)</text>`;
    svg += `<text transform="translate(${ox + 14} ${oy + M.t + (PH - M.t - M.b) / 2}) rotate(-90)" text-anchor="middle">PSNR dB (union of coverage)</text>`;
    const cc = pts.filter(p => p.r.kind === 'anchor').sort((a, b) => a.x - b.x);
    svg += `<polyline fill="none" stroke="#555" stroke-width="1.6" points="${cc.map(p => `${X(p.x)},${Y(p.y)}`).join(' ')}"/>`;
    for (const p of cc) {
      svg += `<circle cx="${X(p.x)}" cy="${Y(p.y)}" r="3.5" fill="#555"/>`;
      svg += `<text x="${X(p.x) + 5}" y="${Y(p.y) + 14}" fill="#333" font-size="11">${esc(p.r.name)}</text>`;
    }
    for (const p of pts.filter(p => p.r.kind === 'candidate')) {
      svg += marker(X(p.x), Y(p.y), p.r.errorTarget, colours[cands.indexOf(p.r.base) % colours.length]);
    }
  });
  // legend
  let lx = 20;
  const ly = height - 30;
  svg += `<line x1="${lx}" x2="${lx + 24}" y1="${ly}" y2="${ly}" stroke="#555" stroke-width="1.6"/><circle cx="${lx + 12}" cy="${ly}" r="3.5" fill="#555"/>`;
  const lab = labels(scores.meta);
  svg += `<text x="${lx + 30}" y="${ly + 4}">${lab.custom ? esc(`${lab.anchors} (double-sided)`) : 'ContextCapture L14..L19 (flat, double-sided)'}</text>`;
  lx += 300;
  cands.forEach((c, i) => {
    svg += `<rect x="${lx}" y="${ly - 6}" width="12" height="12" fill="${colours[i % colours.length]}"/><text x="${lx + 17}" y="${ly + 4}">${esc(c)}</text>`;
    lx += 24 + 7.5 * c.length;
  });
  for (const [et, s] of Object.entries(shapes)) {
    svg += marker(lx + 6, ly, Number(et), '#bbb') + `<text x="${lx + 16}" y="${ly + 4}">errorTarget ${et}${s ? '' : ''}</text>`;
    lx += 115;
  }
  svg += `</svg>`;
  return { svg, width, height };
}

async function writePlot(scores, rows, pngPath, svgPath) {
  const { svg, width, height } = svgPlot(scores, rows);
  writeFileSync(svgPath, svg);
  const browser = await launchBrowser();
  try {
    const context = await browser.newContext({ viewport: { width, height }, deviceScaleFactor: 1 });
    await context.route('**/*', route => route.abort());  // the page is inline: nothing to fetch
    const page = await context.newPage();
    await page.setContent(`<!doctype html><html><body style="margin:0">${svg}</body></html>`);
    await page.screenshot({ path: pngPath, clip: { x: 0, y: 0, width, height } });
  } finally {
    await browser.close();
  }
}

const f2 = x => (x === undefined || x === null ? '-' : Number.isFinite(x) ? x.toFixed(2) : 'inf');
const f4 = x => (x === undefined || x === null ? '-' : x.toFixed(4));
const sgn = x => (x === undefined ? '-' : (x >= 0 ? '+' : '') + x.toFixed(2));

// What the reference and the anchors are (--ref-label, --anchor-label; production5's by default).
function labels(m) {
  const custom = !!(opts['ref-label'] || m.refLabel);
  return {
    custom,
    ref: opts['ref-label'] || m.refLabel || "ContextCapture's L19",
    refShort: opts['ref-label'] || m.refLabel || 'L19',
    anchors: opts['anchor-label'] || m.anchorLabel || 'CC',
  };
}

const esc1 = s => String(s).replace(/\|/g, '/');

async function report(outDir) {
  const out = resolve(outDir || opts.out);
  const scores = JSON.parse(readFileSync(join(out, 'scores.json'), 'utf8'));
  const rows = aggregate(scores);
  const m = scores.meta;
  const sh = c => { try { return execSync(c, { encoding: 'utf8' }).trim(); } catch { return '?'; } };
  const cpu = sh("lscpu | sed -n 's/^Model name: *//p'"), ncpu = sh('nproc');
  const commit = m.commit || gitCommit();
  const L = [];
  const lab = labels(m);
  L.push(`# Viewer fidelity: ${lab.custom ? esc1(m.title || 'a tileset') : 'production5'} (what a browser draws)`, '');
  L.push(`Generated by \`bench/quality/viewer/viewer_bench.mjs\` on ${m.date.slice(0, 16).replace('T', ' ')} UTC; machine: ${cpu}, ${ncpu} cores` +
    ` (shared with other work), no GPU (WebGL through SwiftShader); tree at commit ${commit}; ${Math.round(m.seconds)} s for the renders and scores.`);
  if (m.commands) L.push('', `Commands: ${m.commands}`);
  L.push('', `Browser stack: three.js r187 + 3d-tiles-renderer 0.5.3 in headless Debian chromium (playwright-core), WebGL through SwiftShader;` +
    ` ${m.width}x${m.height} px, vertical fov ${m.fov} deg, near ${m.near.toFixed(1)} m / far ${m.far.toFixed(0)} m for every tileset,` +
    ` ReorientationPlugin (up +z, recenter) given the reference's geographic origin so every tileset has the same scene frame.` +
    ` Views: look-at point = the centre of the reference's root box; horizontal diagonal D = ${m.diagonal.toFixed(1)} m;` +
    ` per distance (${m.factors.join(' / ')} x D) ${m.quick ? 'a nadir and one oblique (quick run)' : `one nadir view + ${m.azimuths} obliques at ${360 / m.azimuths} deg azimuth steps, ${m.elevation} deg elevation`}` +
    ` = ${scores.views.length} views. Every view is a cold start (fresh browser context, empty cache), rendered once the renderer is idle` +
    ` (nothing queued, downloading, parsing or being processed for 10 frames, camera still).`);
  L.push('', `- **Reference**: ${lab.ref} as a flat tileset, ${m.supersample}x${m.supersample} samples per pixel (sub-views of a` +
    ` ${m.width * m.supersample}x${m.height * m.supersample} image, box-filtered), texture.anisotropy 16, every material double-sided, cache unlimited.`,
  lab.custom ? `- **${lab.anchors}** (anchors): rendered like the candidates (1 sample per pixel, cold start, the library's mip-mapped sampling) but` +
    ` double-sided and with the LRU cache unlimited, errorTarget 16.` :
  `- **CC L14..L19** (anchor curve): each level of \`citylod convert\` as a flat tileset (root without content, every node of the level a` +
    ` child with geometricError 0), rendered like the candidates (1 sample per pixel, cold start, the library's mip-mapped sampling) but` +
    ` double-sided (like OSG draws them) and with the LRU cache unlimited (a flat L19 exceeds the default 0.4 GB estimate).`,
  `- **Candidates**: \`citylod build\` outputs as a viewer draws them: the library's defaults (LRU cache included), 1 sample per pixel` +
    ` (antialias off, pixel ratio 1), materials as the file says, errorTarget as given.`,
  `- **Metrics** per view, against the reference: PSNR over RGB over the union of both pictures' coverage (a pixel either picture` +
    ` covers; missing geometry is compared with the clear colour #1d2126); SSIM on luma (BT.601), Gaussian window 11x11 sigma 1.5,` +
    ` mean of the SSIM map over the same union. Per distance: MB = mean bytes fetched per view (response bodies of tileset.json and` +
    ` content requests, 10^6 bytes), req = mean requests per view, PSNR from the mean MSE over the distance's views, SSIM = mean.` +
    ` Margin = candidate PSNR minus ${lab.anchors}'s PSNR at the candidate's bytes, interpolated in log(bytes) between the two nearest ${lab.anchors} ${lab.custom ? 'anchors' : 'levels'}` +
    ` (flat outside ${lab.anchors}'s range: then the nearest ${lab.custom ? 'anchor' : 'level'}'s PSNR, marked).`);
  for (const f of m.factors) {
    const v0 = scores.views.find(v => v.factor === f);
    const refRun = scores.runs.find(r => r.kind === 'reference');
    const refViews = refRun ? refRun.views.filter(v => v.factor === f) : [];
    const refCov = refViews.length ? refViews.reduce((s, v) => s + v.coverage, 0) / refViews.length : NaN;
    L.push('', `## Distance ${f} x D (${v0.distance.toFixed(0)} m), ${scores.views.filter(v => v.factor === f).length} views` +
      ` (reference: coverage ${refCov.toFixed(4)} of the pixels, ${refViews.length ? (refViews.reduce((s, v) => s + v.bytes, 0) / refViews.length / 1e6).toFixed(2) : '?'} MB per view)`, '',
      `| tileset | errorTarget | MB/view | req/view | PSNR dB | SSIM | coverage | margin to ${lab.anchors} dB |`, '|---|---|---|---|---|---|---|---|');
    for (const r of rows) {
      const p = r.per[f];
      if (!p) continue;
      const name = r.kind === 'anchor' ? `${lab.anchors} ${r.name}` : r.base;
      L.push(`| ${name} | ${r.kind === 'anchor' ? '(flat)' : r.errorTarget} | ${(p.bytes / 1e6).toFixed(2)} | ${p.requests.toFixed(1)} | ${f2(p.psnr)} | ${f4(p.ssim)} | ${p.coverage.toFixed(4)} |` +
        ` ${r.kind === 'candidate' ? `${sgn(p.margin)} (${p.marginHow})` : ''}${p.refused ? ` refused tiles in ${p.refused} views` : ''} |`);
    }
  }
  // summary
  L.push('', `## Summary (PSNR dB / MB per view; margin to ${lab.anchors})`, '', `| tileset | ${m.factors.map(f => `${f} x D`).join(' | ')} |`, `|---|${m.factors.map(() => '---').join('|')}|`);
  for (const r of rows) {
    const cells = m.factors.map(f => { const p = r.per[f]; return p ? `${f2(p.psnr)} / ${(p.bytes / 1e6).toFixed(2)}${r.kind === 'candidate' ? ` (${sgn(p.margin)})` : ''}` : '-'; });
    L.push(`| ${r.kind === 'anchor' ? `${lab.anchors} ${r.name}` : r.name} | ${cells.join(' | ')} |`);
  }
  // oddities
  const notes = [], expected = new Set();
  // printed by 3d-tiles-renderer 0.5.3 for every tileset whose asset.version is 1.1 (names no feature)
  const EXPECTED = /TilesRenderer: tiles versions at 1\.1 or higher have limited support/;
  for (const run of scores.runs) {
    const msgs = distinct(run.views.flatMap(v => v.console || []));
    const A = x => (Array.isArray(x) ? x : []);
    // DRACOLoader's decoder files (draco_wasm_wrapper.js, draco_decoder.wasm) are now and then
    // reported as net::ERR_ABORTED by playwright although the decoder ran (no tile failed, the
    // render is complete): counted apart from the tiles' own failures
    const lib = x => /\/node_modules\/three\/examples\/jsm\/libs\/draco\//.test(x.url) && x.error === 'net::ERR_ABORTED';
    const tileFailed = v => A(v.failedRequests).filter(x => !lib(x));
    const libAborted = run.views.filter(v => A(v.failedRequests).some(lib));
    const libBad = libAborted.filter(v => A(v.failures).length || v.failed).length;
    if (libAborted.length) notes.push(`- ${run.name}: a Draco decoder file reported net::ERR_ABORTED in ${libAborted.length} of ${run.views.length} views (tiles failed to load in ${libBad} of them)`);
    const bad = run.views.filter(v => A(v.failures).length || tileFailed(v).length || A(v.offMachine).length || v.failed);
    const refused = run.views.filter(v => v.refused);
    if (bad.length) notes.push(`- ${run.name}: failures in ${bad.length} views: ${bad.map(v => `${v.view}: ${JSON.stringify([...A(v.failures), ...tileFailed(v), ...A(v.offMachine), ...(v.failed ? [`${v.failed} tiles failed`] : [])]).slice(0, 300)}`).join('; ')}`);
    const late = run.views.filter(v => A(v.lateFailedRequests).length);
    if (late.length) notes.push(`- ${run.name}: requests aborted by closing the context after the capture in ${late.length} views: ${late.map(v => `${v.view}: ${v.lateFailedRequests.map(x => x.url.replace(/^https?:\/\/[^/]+/, '')).join(' ')}`).join('; ').slice(0, 400)}`);
    if (refused.length) notes.push(`- ${run.name}: the LRU cache refused tiles in ${refused.length} views (${refused.map(v => `${v.view}: ${v.refused}`).join(', ')})`);
    for (const x of msgs) {
      if (EXPECTED.test(x.text)) { expected.add(run.name); continue; }
      notes.push(`- ${run.name}: console \`${x.text.slice(0, 160)}\` (${x.count} of ${run.views.length} views)`);
    }
  }
  const maxA = [...new Set(scores.runs.flatMap(r => r.views.map(v => v.maxAnisotropy)))];
  L.push('', '## Notes', '', `- WebGL max anisotropy reported by SwiftShader: ${maxA.join(', ')}.`,
    `- Render time per run (s): ${scores.runs.map(r => `${r.name} ${Math.round(r.seconds)}`).join(', ')}.`,
    ...(expected.size ? [`- Every view of ${[...expected].join(', ')} printed 3d-tiles-renderer's \`tiles versions at 1.1 or higher have limited support\` warning (expected: printed for any 3D Tiles 1.1 tileset).`] : []),
    ...notes);
  L.push('', `Raw per-view figures (bytes, requests, PSNR, SSIM, coverage, time to idle, console): \`OUT/scores.json\`; renders: \`OUT/png/<run>/<view>.png\`.`, '');
  const md = opts.results ? resolve(opts.results) : join(out, 'RESULTS-viewer.md');
  writeFileSync(md, L.join('\n'));
  console.log(L.join('\n'));
  const plot = opts.plot ? resolve(opts.plot) : join(out, 'viewer-rd.png');
  await writePlot(scores, rows, plot, join(out, 'viewer-rd.svg'));
  console.log(`table: ${md}\nplot: ${plot}`);
}

// ---------------------------------------------------------------------------------------------
async function selfcheck() {
  if (!opts.tileset) throw new Error('--tileset TILESET.json needed');
  const W = num('width', 640), H = num('height', 360), nViews = num('views', 2);
  const { mounts, urls } = mountsFor([opts.tileset]);
  const { server, origin } = await startServer(mounts);
  const browser = await launchBrowser();
  const result = { tileset: resolve(opts.tileset), width: W, height: H, pairs: [], ok: false };
  try {
    const probe = await probeFrame(browser, origin, urls[0], W, H);
    const frame = frameOf(probe);
    const vs = makeViews(probe, { factors: [0.6], azimuths: 8, elevation: 40 });
    const base = { width: W, height: H, fov: 60, near: vs.diagonal / 20, far: vs.diagonal * 20, frame, tileset: urls[0], errorTarget: 16 };
    const jobs = vs.views.slice(0, nViews).map(v => ({ view: v, mode: 'candidate' }));
    jobs.push({ view: vs.views[0], mode: 'reference', settings: { ...SETTINGS.reference, supersample: num('supersample', 2) } });
    for (const j of jobs) {
      const cfg = { ...base, ...(j.settings || SETTINGS[j.mode]), pose: j.view.pose };
      const a = await renderView(browser, origin, cfg), b = await renderView(browser, origin, cfg);
      const pair = { view: j.view.name, mode: j.mode, ok: a.ok && b.ok, error: a.error || b.error || null };
      if (pair.ok) {
        const ia = toImage(a), ib = toImage(b);
        pair.identical = identical(a, b);
        pair.coverage = coverage(ia);
        pair.bytes = [a.bytes, b.bytes];
        if (!pair.identical) { let k = 0; for (let i = 0; i < ia.rgb.length; i++) if (ia.rgb[i] !== ib.rgb[i]) k++; pair.differingValues = k; }
        pair.ok = pair.identical && pair.coverage > 0.01;
      }
      result.pairs.push(pair);
      console.log(JSON.stringify(pair));
    }
    result.ok = result.pairs.every(p => p.ok);
  } finally {
    await browser.close();
    server.close();
  }
  if (opts.out) { mkdirSync(dirname(resolve(opts.out)), { recursive: true }); writeFileSync(resolve(opts.out), JSON.stringify(result, null, 2) + '\n'); }
  console.log(result.ok ? 'selfcheck: every pair pixel-identical and non-empty' : 'selfcheck FAILED');
  return result.ok;
}

// ---------------------------------------------------------------------------------------------
try {
  if (cmd === 'flatten') {
    if (!argv[1]) throw new Error('flatten CC_DIR');
    flatten(resolve(argv[1]));
  } else if (cmd === 'leaves') {
    if (!argv[1] || !argv[2]) throw new Error('leaves TILESET.json OUT_DIR');
    leaves(argv[1], resolve(argv[2]));
  } else if (cmd === 'bench') {
    await bench();
  } else if (cmd === 'report') {
    await report(opts.out);
  } else if (cmd === 'selfcheck') {
    process.exitCode = (await selfcheck()) ? 0 : 1;
  } else {
    console.error('usage: viewer_bench.mjs flatten CC_DIR | leaves TILESET.json OUT_DIR | bench --out DIR --ref T.json [--anchor N=T.json ...] [--cand N=T.json[@ET,...] ...] | report --out DIR | selfcheck --tileset T.json');
    process.exitCode = 2;
  }
} catch (e) {
  console.error(String(e && e.stack || e));
  process.exitCode = 1;
}
