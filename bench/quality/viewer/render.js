// One render of one tileset from one pose, as the project's viewer draws it (tools/viewer/main.js:
// three.js WebGLRenderer with antialias off and pixel ratio 1, TilesRenderer with
// GLTFExtensionsPlugin + DRACOLoader and ReorientationPlugin up '+z' recenter,
// setResolutionFromRenderer every frame), then the pixels once the renderer is idle.
//
// Settings: window.BENCH_CONFIG (set by lib.mjs before the page loads):
//   tileset        URL of tileset.json
//   errorTarget    screen-space error target in px (the library's default is 16)
//   width, height  canvas size in CSS px = device px (pixel ratio 1)
//   fov, near, far camera (vertical fov in degrees; near/far fixed for every tileset)
//   frame          null: ReorientationPlugin decides (auto); {lat, lon, height} (radians, m): the
//                  plugin is given this geographic origin, so every tileset of one production gets
//                  the same scene frame; {center: [x, y, z]}: non-georeferenced, the plugin's
//                  up '+z' rotation with this point (tileset coordinates) moved to the origin
//   pose           null: probe only (report the frame); {position, target, up} in scene coordinates
//   supersample    S: render S x S sub-views (camera.setViewOffset of a W*S x H*S image) and
//                  return per-pixel sums of the S*S samples (a box filter); 1: one sample per pixel
//   anisotropy     null: textures as loaded; N: texture.anisotropy = N on every loaded texture
//   doubleSided    true: material.side = DoubleSide on every loaded material; false: as the file says
//   stableOrder    true: each mesh gets a renderOrder from a hash of its content URI and its index
//                  in the tile, so ties in the depth buffer resolve the same way every run (three
//                  sorts opaque objects by material id first, and ids follow parse completion order)
//   cacheBytes     null: the LRU cache's default byte limits (0.3 / 0.4 GB); N: minBytesSize and
//                  maxBytesSize = N (a full cache refuses tiles: stats.refused, reported)
//   stillFrames    frames with nothing queued/downloading/parsing/processing before the capture
//   timeoutMs
// Result (window.bench.result): { ok, error, probe | pixels (base64), format ('rgba8' | 'sum16'),
//   stats, messages, failures, maxAnisotropy, drawingBuffer, msToIdle, frames }
import { Box3, Color, DoubleSide, MathUtils, Matrix4, PerspectiveCamera, Scene, Sphere, Vector3, WebGLRenderer } from 'three';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';
import { TilesRenderer } from '3d-tiles-renderer';
import { GLTFExtensionsPlugin, ReorientationPlugin } from '3d-tiles-renderer/plugins';

const cfg = {
  errorTarget: 16, width: 1280, height: 720, fov: 60, near: 10, far: 20000, frame: null, pose: null,
  supersample: 1, anisotropy: null, doubleSided: false, stableOrder: true, cacheBytes: null, stillFrames: 10, timeoutMs: 240000,
  ...(window.BENCH_CONFIG || {}),
};
const BACKGROUND = 0x1d2126;  // the viewer's clear colour (cleared with alpha 0: coverage = alpha)

const messages = [];
for (const level of ['warn', 'error']) {
  const original = console[level].bind(console);
  console[level] = (...args) => { messages.push({ level, text: args.map(String).join(' ') }); original(...args); };
}
window.addEventListener('error', e => messages.push({ level: 'error', text: `uncaught: ${e.message}` }));
window.addEventListener('unhandledrejection', e => messages.push({ level: 'error', text: `unhandled rejection: ${e.reason}` }));

let resolveResult;
window.bench = { result: new Promise(r => { resolveResult = r; }), config: cfg };
let finished = false;
function finish(obj) {
  if (finished) return;
  finished = true;
  renderer.setAnimationLoop(null);
  resolveResult({ messages, failures, ...obj });
}

const W = cfg.width, H = cfg.height;
const renderer = new WebGLRenderer({ antialias: false, alpha: true });
renderer.setPixelRatio(1);
renderer.setSize(W, H);
renderer.setClearColor(new Color(BACKGROUND), 0);
document.body.appendChild(renderer.domElement);
const gl = renderer.getContext();

const scene = new Scene();
const camera = new PerspectiveCamera(cfg.fov, W / H, cfg.near, cfg.far);

const dracoLoader = new DRACOLoader();
dracoLoader.setDecoderPath('/node_modules/three/examples/jsm/libs/draco/');

const tiles = new TilesRenderer(cfg.tileset);
tiles.errorTarget = cfg.errorTarget;
if (cfg.cacheBytes !== null) { tiles.lruCache.minBytesSize = cfg.cacheBytes; tiles.lruCache.maxBytesSize = cfg.cacheBytes; }
tiles.registerPlugin(new GLTFExtensionsPlugin({ dracoLoader }));
const geo = cfg.frame && cfg.frame.lat !== undefined ? cfg.frame : null;
tiles.registerPlugin(new ReorientationPlugin(geo ? { up: '+z', recenter: true, lat: geo.lat, lon: geo.lon, height: geo.height }
  : { up: '+z', recenter: true }));
tiles.setCamera(camera);
tiles.setResolutionFromRenderer(camera, renderer);
scene.add(tiles.group);

const failures = [];
tiles.addEventListener('load-error', e => {
  failures.push({ url: String(e.url), error: String(e.error) });
  console.error(`tile failed: ${e.url}: ${e.error}`);
});

function fnv1a(s) {
  let h = 0x811c9dc5;
  for (let i = 0; i < s.length; i++) { h ^= s.charCodeAt(i); h = Math.imul(h, 0x01000193) >>> 0; }
  return h;
}
const maxAnisotropy = renderer.capabilities.getMaxAnisotropy();
tiles.addEventListener('load-model', ({ scene: model, tile }) => {
  const key = fnv1a(String(tile?.content?.uri ?? '')) % 1000003;
  let k = 0;
  model.traverse(o => {
    if (!o.isMesh) return;
    if (cfg.stableOrder) o.renderOrder = key * 1024 + Math.min(k++, 1023);
    for (const m of Array.isArray(o.material) ? o.material : [o.material]) {
      if (cfg.doubleSided) m.side = DoubleSide;
      if (cfg.anisotropy !== null) {
        for (const t of Object.values(m)) if (t && t.isTexture) t.anisotropy = cfg.anisotropy;
      }
      m.needsUpdate = true;
    }
  });
});

// The scene frame: after ReorientationPlugin's own handler (registered first).
let rooted = false, probe = null;
tiles.addEventListener('load-root-tileset', () => {
  if (cfg.frame && cfg.frame.center) {
    const c = new Vector3().fromArray(cfg.frame.center);
    tiles.group.position.copy(c).applyEuler(tiles.group.rotation).multiplyScalar(-1);
  }
  tiles.group.updateMatrixWorld(true);
  const sphere = new Sphere();
  tiles.getBoundingSphere(sphere);
  const box = new Box3(), m = new Matrix4();
  tiles.getOrientedBoundingBox(box, m);
  m.premultiply(tiles.group.matrixWorld);
  const corners = [];
  for (let i = 0; i < 8; i++) {
    corners.push(new Vector3(i & 1 ? box.max.x : box.min.x, i & 2 ? box.max.y : box.min.y, i & 4 ? box.max.z : box.min.z)
      .applyMatrix4(m).toArray());
  }
  const minR = Math.min(...tiles.ellipsoid.radius);
  let cart = null;
  if (sphere.center.length() > minR * 0.5) {
    cart = {};
    tiles.ellipsoid.getPositionToCartographic(sphere.center, cart);
    cart = { lat: cart.lat, lon: cart.lon, height: cart.height };
  }
  probe = { geo: cart, center: sphere.center.toArray(), radius: sphere.radius, corners };
  rooted = true;
  if (!cfg.pose) finish({ ok: true, probe });
});

if (cfg.pose) {
  camera.position.fromArray(cfg.pose.position);
  camera.up.fromArray(cfg.pose.up || [0, 1, 0]);
  camera.lookAt(new Vector3().fromArray(cfg.pose.target));
  camera.updateMatrixWorld();
}

function busy() {
  const s = tiles.stats;
  return s.queued + s.downloading + s.parsing > 0 || tiles.isLoading || tiles.downloadQueue.running ||
    tiles.parseQueue.running || tiles.processNodeQueue.running;
}

// Reads the canvas right after a render (same task, so the drawing buffer is still there);
// rows top to bottom.
function readFrame(buf) {
  gl.readPixels(0, 0, W, H, gl.RGBA, gl.UNSIGNED_BYTE, buf);
}

function toBase64(bytes) {
  let s = '';
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  return btoa(s);
}

function capture() {
  const S = cfg.supersample;
  const frame = new Uint8Array(W * H * 4);
  let out, format;
  if (S === 1) {
    renderer.render(scene, camera);
    readFrame(frame);
    out = new Uint8Array(W * H * 4);
    for (let y = 0; y < H; y++) out.set(frame.subarray((H - 1 - y) * W * 4, (H - y) * W * 4), y * W * 4);
    format = 'rgba8';
  } else {
    // Sub-view (i, j) of the W*S x H*S image: its pixel (x, y) (top-down) is full-image pixel
    // (i*W + x, j*H + y), which falls into output pixel ((i*W + x) / S, (j*H + y) / S).
    const sums = new Uint16Array(W * H * 4);
    for (let j = 0; j < S; j++) {
      for (let i = 0; i < S; i++) {
        camera.setViewOffset(W * S, H * S, i * W, j * H, W, H);
        renderer.render(scene, camera);
        readFrame(frame);
        for (let y = 0; y < H; y++) {
          const oy = Math.floor((j * H + y) / S), src = (H - 1 - y) * W * 4;
          for (let x = 0; x < W; x++) {
            const o = (oy * W + Math.floor((i * W + x) / S)) * 4, p = src + x * 4;
            sums[o] += frame[p]; sums[o + 1] += frame[p + 1]; sums[o + 2] += frame[p + 2]; sums[o + 3] += frame[p + 3];
          }
        }
      }
    }
    camera.clearViewOffset();
    out = new Uint8Array(sums.buffer);
    format = 'sum16';
  }
  return { pixels: toBase64(out), format };
}

const t0 = performance.now();
let frames = 0, quiet = 0;
renderer.setAnimationLoop(() => {
  if (performance.now() - t0 > cfg.timeoutMs) {
    finish({ ok: false, error: `not idle after ${cfg.timeoutMs} ms`, stats: { ...tiles.stats } });
    return;
  }
  camera.updateMatrixWorld();
  tiles.setResolutionFromRenderer(camera, renderer);
  tiles.update();
  renderer.render(scene, camera);
  frames++;
  if (!cfg.pose || !rooted) return;
  quiet = busy() ? 0 : quiet + 1;
  if (quiet < cfg.stillFrames) return;
  const msToIdle = performance.now() - t0;
  try {
    const px = capture();
    finish({
      ok: true, ...px, width: W, height: H, supersample: cfg.supersample, msToIdle, frames,
      msCapture: performance.now() - t0 - msToIdle, maxAnisotropy, probe,
      drawingBuffer: [gl.drawingBufferWidth, gl.drawingBufferHeight],
      stats: { ...tiles.stats }, cacheBytesUsed: tiles.lruCache.cachedBytes,
    });
  } catch (e) {
    finish({ ok: false, error: String(e && e.stack || e) });
  }
});
