// citylod viewer: shows one 3D Tiles tileset with three.js and 3d-tiles-renderer.
//
// Georeferenced tilesets (an ECEF root transform, as citylod writes from the production's SRS)
// are moved to the origin by ReorientationPlugin: the root's centre on the ellipsoid becomes
// (0, 0, 0) with the local up along three.js +Y. Tilesets without a geographic placement are
// recentred and turned from 3D Tiles' Z-up to +Y up. The camera is then framed on the root
// bounding volume.
//
// For tests, window.citylod exposes: ready (a Promise resolved at the first frame showing a tile),
// stats(), idle() (resolves when nothing is queued, downloading or parsing and the camera is
// still), flyTo(path, framesPerLeg), defaultPath(), messages (console warnings and errors seen by the
// page) and failures (tiles that failed to load).
import {
  MathUtils, PerspectiveCamera, Scene, Sphere, Vector3, WebGLRenderer, Color,
} from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';
import { TilesRenderer } from '3d-tiles-renderer';
import { DebugTilesPlugin, GLTFExtensionsPlugin, ReorientationPlugin } from '3d-tiles-renderer/plugins';
// Not part of the package's build entry points in 0.5.3; the source module imports only three.
import { TilesetValidationPlugin } from '3d-tiles-renderer/src/three/plugins/TilesetValidationPlugin.js';

const params = new URLSearchParams(location.search);
const tilesetUrl = params.get('tileset') || '/tiles/tileset.json';
const errorTarget = Number(params.get('errorTarget') || 16);
const validate = params.get('validate') === '1';
const debug = params.get('debug') === '1';
const useControls = params.get('controls') !== '0';
const BACKGROUND = 0x1d2126;

// Console warnings and errors (ours, three's, 3d-tiles-renderer's) and uncaught errors.
const messages = [];
for (const level of ['warn', 'error']) {
  const original = console[level].bind(console);
  console[level] = (...args) => {
    messages.push({ level, text: args.map(String).join(' ') });
    original(...args);
  };
}
window.addEventListener('error', e => messages.push({ level: 'error', text: `uncaught: ${e.message}` }));
window.addEventListener('unhandledrejection', e => messages.push({ level: 'error', text: `unhandled rejection: ${e.reason}` }));

// Bytes and requests of the tileset, from resource timing (same origin, so sizes are exposed).
performance.setResourceTimingBufferSize(100000);
const transfer = { bytes: 0, requests: 0 };
new PerformanceObserver(list => {
  for (const e of list.getEntries()) {
    if (!new URL(e.name).pathname.startsWith('/tiles/')) continue;
    transfer.requests++;
    transfer.bytes += e.encodedBodySize || e.transferSize || 0;
  }
}).observe({ type: 'resource', buffered: true });

const renderer = new WebGLRenderer({ antialias: false });
renderer.setPixelRatio(1);
renderer.setSize(innerWidth, innerHeight);
renderer.setClearColor(new Color(BACKGROUND));
document.body.appendChild(renderer.domElement);

const scene = new Scene();
const camera = new PerspectiveCamera(60, innerWidth / innerHeight, 0.1, 1e6);
const controls = useControls ? new OrbitControls(camera, renderer.domElement) : null;

const dracoLoader = new DRACOLoader();
dracoLoader.setDecoderPath('/node_modules/three/examples/jsm/libs/draco/');

const tiles = new TilesRenderer(tilesetUrl);
tiles.errorTarget = errorTarget;
tiles.registerPlugin(new GLTFExtensionsPlugin({ dracoLoader }));
tiles.registerPlugin(new ReorientationPlugin({ up: '+z', recenter: true }));
if (validate) tiles.registerPlugin(new TilesetValidationPlugin());
if (debug) tiles.registerPlugin(new DebugTilesPlugin({ displayBoxBounds: true }));
tiles.setCamera(camera);
tiles.setResolutionFromRenderer(camera, renderer);
scene.add(tiles.group);

// Milliseconds since navigation start at which loading milestones were reached.
const timeline = { modulesLoaded: performance.now(), rootTileset: null, firstModel: null, firstFrame: null };
tiles.addEventListener('load-root-tileset', () => { timeline.rootTileset = performance.now(); });
const loadedContents = new Set();  // content URIs whose models were loaded (and validated)
tiles.addEventListener('load-model', ({ tile }) => {
  if (timeline.firstModel === null) timeline.firstModel = performance.now();
  if (tile?.content?.uri) loadedContents.add(tile.content.uri);
});

const failures = [];
tiles.addEventListener('load-error', e => {
  failures.push({ url: String(e.url), error: String(e.error) });
  console.error(`tile failed: ${e.url}: ${e.error}`);
});

// The framed sphere around the root bounding volume, in scene coordinates.
const frame = new Sphere(new Vector3(), 1);
let framed = false;
function frameCamera() {
  tiles.group.updateMatrixWorld(true);
  tiles.getBoundingSphere(frame);
  frame.applyMatrix4(tiles.group.matrixWorld);
  const r = Math.max(frame.radius, 1e-3);
  camera.near = r / 1000;
  camera.far = r * 100;
  camera.updateProjectionMatrix();
  setPose(pathPose({ az: 30, el: 50, dist: 1.0 }));
  framed = true;
}
tiles.addEventListener('load-root-tileset', frameCamera);  // after ReorientationPlugin's own handler

// A pose in frame units: looking at centre + (tx, 0, tz)·r from azimuth/elevation (degrees) at
// dist·(distance that fits the sphere in the view).
function pathPose({ az = 0, el = 45, dist = 1, tx = 0, tz = 0 }) {
  const r = frame.radius;
  const fit = r / Math.sin(MathUtils.degToRad(camera.fov / 2));
  const a = MathUtils.degToRad(az), e = MathUtils.degToRad(el);
  const target = frame.center.clone().add(new Vector3(tx * r, 0, tz * r));
  const dir = new Vector3(Math.cos(e) * Math.sin(a), Math.sin(e), Math.cos(e) * Math.cos(a));
  return { position: target.clone().addScaledVector(dir, fit * dist), target };
}

function setPose({ position, target }) {
  camera.position.copy(position);
  camera.lookAt(target);
  if (controls) controls.target.copy(target);
  camera.updateMatrixWorld();
  lastMove = frameCount;
}

// The scripted flight of the browser test: overview, closer oblique passes, a low nadir look.
function defaultPath() {
  return [
    { az: 30, el: 50, dist: 1.0 },
    { az: 75, el: 40, dist: 0.6, tx: 0.2 },
    { az: 140, el: 35, dist: 0.4, tx: 0.3, tz: -0.2 },
    { az: 220, el: 60, dist: 0.35, tx: -0.2, tz: -0.3 },
    { az: 300, el: 85, dist: 0.3, tx: -0.3, tz: 0.2 },
    { az: 340, el: 30, dist: 0.12, tx: 0.1, tz: 0.1 },
  ];
}

// The flight advances per rendered frame, not per millisecond, so that the poses the renderer
// sees (and so the tiles it requests) do not depend on how fast this machine renders.
let flight = null;  // { poses, framesPerLeg, frame, resolve }
function flyTo(path, framesPerLeg = 8) {
  if (!framed) return Promise.reject(new Error('tileset not loaded yet'));
  return new Promise(resolve => {
    flight = { poses: path.map(pathPose), framesPerLeg, frame: 0, resolve };
  });
}
function stepFlight() {
  const { poses, framesPerLeg, resolve } = flight;
  const t = flight.frame++ / framesPerLeg;
  if (t >= poses.length - 1) {
    setPose(poses[poses.length - 1]);
    flight = null;
    resolve();
    return;
  }
  const i = Math.floor(t), f = MathUtils.smoothstep(t - i, 0, 1);
  setPose({
    position: poses[i].position.clone().lerp(poses[i + 1].position, f),
    target: poses[i].target.clone().lerp(poses[i + 1].target, f),
  });
}

let frameCount = 0, lastMove = 0, firstFrameMs = null, resolveReady;
const ready = new Promise(r => { resolveReady = r; });
const frameTimes = [];
let idleWaiters = [];
let quietFrames = 0;

function pending() {
  const s = tiles.stats;
  return s.queued + s.downloading + s.parsing;
}

function stats() {
  const s = tiles.stats;
  return {
    now: performance.now(),  // ms since navigation start
    frames: frameCount,
    fps: frameTimes.length > 1 ? (frameTimes.length - 1) * 1000 / (frameTimes[frameTimes.length - 1] - frameTimes[0]) : 0,
    firstFrameMs,
    timeline: { ...timeline },
    tilesLoaded: s.loaded,
    tilesVisible: s.visible,
    tilesActive: s.active,
    queued: s.queued, downloading: s.downloading, parsing: s.parsing, failed: s.failed,
    bytes: transfer.bytes, requests: transfer.requests,
    errorTarget: tiles.errorTarget,
    frame: { center: frame.center.toArray(), radius: frame.radius },
    camera: camera.position.toArray(),
  };
}

// Looks at the whole tileset again from the framing pose (for a final check at another error target).
function overview() { setPose(pathPose(defaultPath()[0])); }

function idle(stillFrames = 5) {
  return new Promise(resolve => idleWaiters.push({ resolve, stillFrames }));
}

const overlay = document.getElementById('overlay');
let lastOverlay = 0;

renderer.setAnimationLoop(() => {
  const now = performance.now();
  if (flight) stepFlight();
  else if (controls) controls.update();
  camera.updateMatrixWorld();
  tiles.setResolutionFromRenderer(camera, renderer);
  tiles.update();
  renderer.render(scene, camera);
  frameCount++;

  frameTimes.push(now);
  while (frameTimes.length > 2 && now - frameTimes[0] > 1000) frameTimes.shift();

  if (firstFrameMs === null && framed && tiles.stats.visible > 0) {
    firstFrameMs = now;  // since navigation start
    timeline.firstFrame = now;
    resolveReady(stats());
  }

  quietFrames = pending() === 0 && !flight && framed ? quietFrames + 1 : 0;
  if (idleWaiters.length) {
    const still = frameCount - lastMove;
    idleWaiters = idleWaiters.filter(w => {
      if (quietFrames >= w.stillFrames && still >= w.stillFrames) { w.resolve(stats()); return false; }
      return true;
    });
  }

  if (now - lastOverlay > 250) {
    lastOverlay = now;
    const s = stats();
    overlay.textContent =
      `${s.fps.toFixed(1)} fps\n` +
      `tiles  ${s.tilesLoaded} loaded, ${s.tilesVisible} visible, ${pending()} pending, ${s.failed} failed\n` +
      `bytes  ${(s.bytes / 1048576).toFixed(2)} MiB in ${s.requests} requests\n` +
      `error target ${s.errorTarget}px` + (messages.length ? `\n${messages.length} warnings/errors` : '');
  }
});

addEventListener('resize', () => {
  camera.aspect = innerWidth / innerHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(innerWidth, innerHeight);
});

window.citylod = {
  ready, stats, idle, flyTo, defaultPath, overview, messages, failures, tiles, camera,
  loadedContents: () => [...loadedContents],
};
