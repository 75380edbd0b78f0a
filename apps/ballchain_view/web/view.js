// SPDX-License-Identifier: BSD-3-Clause
// ballchain_view's page (docs/view.md). Loads the fixed scene once
// (scene.json: chain, base frame, sensor poses), then follows the snapshot
// stream (/events, Server-Sent Events): each event replaces the newest
// snapshot, and an animation frame redraws only when there is a newer one
// (or the camera moved): the page draws at the stream's rate and idles
// between. The scene is in mm, world frame, z up.
// window.ballchainView.state says what is drawn (for tests).
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { ScrollingPlot } from './plot.js';

const MM = 1000;                 // scene units per metre
const TRAIL_S = 2;               // the tip's trail
const TRAIL_CAPACITY = 512;      // points: 2 s at up to 120 snapshots/s, with room
const LABEL_PERIOD_MS = 200;     // text sprites are redrawn at 5 Hz, not per frame
const ARROW_MAX_MM = 30;         // the longest field arrow
const COLOURS = { est: 0x4f8cff, truth: 0x5bd16b, ell: 0xffd24a, meas: 0xff8c3a, model: 0x3ad7ff, trail: 0xff6bd6 };
const DEG = 180 / Math.PI;

const state = {
  connected: false, snapshots: 0, framesDrawn: 0, fps: 0, lastSeq: null, tip_m: null,
  chainSpheres: 0, trueSpheres: 0, sensors: 0, measuredArrows: 0, modelArrows: 0, ellipsoid: false,
  trailPoints: 0, tipErrorMm: null, chi: null, serverStatus: null, renderer: null, softwareRendering: false,
  error: null,
};
window.ballchainView = { state };

const $ = (id) => document.getElementById(id);
let latest = null;       // the newest snapshot from the stream
let drawnT = null;       // t_s of the snapshot drawn last

function matrixFromRows(R, p) {  // rows of a rotation, position in m -> THREE.Matrix4 in mm
  return new THREE.Matrix4().set(
    R[0][0], R[0][1], R[0][2], p[0] * MM,
    R[1][0], R[1][1], R[1][2], p[1] * MM,
    R[2][0], R[2][1], R[2][2], p[2] * MM,
    0, 0, 0, 1);
}
const toScene = (p) => new THREE.Vector3(p[0] * MM, p[1] * MM, p[2] * MM);

// A text label that always faces the camera (a sprite with its own canvas).
class Label {
  constructor(scene, heightMm = 4) {
    this.canvas = document.createElement('canvas');
    this.canvas.width = 512; this.canvas.height = 64;
    this.texture = new THREE.CanvasTexture(this.canvas);
    this.sprite = new THREE.Sprite(new THREE.SpriteMaterial({ map: this.texture, depthTest: false, transparent: true }));
    this.sprite.scale.set(heightMm * 8, heightMm, 1);
    this.sprite.renderOrder = 10;
    this.text = null;
    scene.add(this.sprite);
  }
  set(text, colour = '#dde3ea') {
    if (text === this.text) return this;
    this.text = text;
    const ctx = this.canvas.getContext('2d');
    ctx.clearRect(0, 0, 512, 64);
    ctx.font = 'bold 34px monospace';
    ctx.fillStyle = colour;
    ctx.textAlign = 'center';
    ctx.fillText(text, 256, 44);
    this.texture.needsUpdate = true;
    return this;
  }
}

function buildScene(scene, setup) {
  const radius = setup.ball_diameter_m * MM / 2;
  scene.add(new THREE.AmbientLight(0xffffff, 0.8));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(100, -150, 300);
  scene.add(sun);
  const grid = new THREE.GridHelper(200, 20, 0x3a4350, 0x262c35);
  grid.rotation.x = Math.PI / 2;  // the sensor plane z = 0
  scene.add(grid);
  scene.add(new THREE.AxesHelper(15));  // world frame at the array's centre

  const base = new THREE.Group();
  base.applyMatrix4(matrixFromRows(setup.base_R, setup.base_p_m));
  base.add(new THREE.AxesHelper(20));
  scene.add(base);
  new Label(scene, 6).set('base').sprite.position.copy(toScene(setup.base_p_m)).add(new THREE.Vector3(0, 0, 6));

  // One instanced draw per chain, low-polygon spheres and Lambert shading:
  // cheap for a software renderer too (docs/view.md, "Cost").
  const chain = (r, material) => {
    const mesh = new THREE.InstancedMesh(new THREE.SphereGeometry(r, 16, 10), material, setup.num_balls);
    mesh.count = 0;
    mesh.frustumCulled = false;
    scene.add(mesh);
    return mesh;
  };
  const balls = chain(radius, new THREE.MeshLambertMaterial({ color: COLOURS.est }));
  const trueBalls = chain(radius * 1.25,
    new THREE.MeshLambertMaterial({ color: COLOURS.truth, transparent: true, opacity: 0.3, depthWrite: false }));

  const ellipsoid = new THREE.Mesh(new THREE.SphereGeometry(1, 24, 12),
    new THREE.MeshLambertMaterial({ color: COLOURS.ell, transparent: true, opacity: 0.85, depthTest: false }));
  // Drawn over the tip's ball: the filter's 3 sigma is often smaller than a ball.
  ellipsoid.renderOrder = 6;
  ellipsoid.matrixAutoUpdate = false;
  ellipsoid.visible = false;
  scene.add(ellipsoid);

  // Fixed capacity: a BufferGeometry's attribute does not grow.
  const trailGeometry = new THREE.BufferGeometry();
  trailGeometry.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3 * TRAIL_CAPACITY), 3));
  const trail = new THREE.Line(trailGeometry, new THREE.LineBasicMaterial({ color: COLOURS.trail }));
  trail.frustumCulled = false;
  scene.add(trail);
  // The truth's centre line, drawn over the estimate's balls: the truth shows even where the two coincide.
  const truthLineGeometry = new THREE.BufferGeometry();
  truthLineGeometry.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3 * setup.num_balls), 3));
  const truthLine = new THREE.Line(truthLineGeometry,
    new THREE.LineBasicMaterial({ color: COLOURS.truth, depthTest: false, transparent: true }));
  truthLine.frustumCulled = false;
  truthLine.renderOrder = 5;
  scene.add(truthLine);

  const board = new THREE.BoxGeometry(8, 8, 1.5);
  const boardMaterial = new THREE.MeshLambertMaterial({ color: 0x2f7d4a });
  const sensors = setup.sensors.map((s) => {
    const body = new THREE.Mesh(board, boardMaterial);
    body.applyMatrix4(matrixFromRows(s.R, s.p_m));
    scene.add(body);
    const origin = toScene(s.p_m);
    const arrow = (colour) => {
      const a = new THREE.ArrowHelper(new THREE.Vector3(0, 0, 1), origin, 10, colour, 3, 2);
      a.visible = false;
      scene.add(a);
      return a;
    };
    const label = new Label(scene, 6);
    label.sprite.position.copy(origin).add(new THREE.Vector3(0, 0, -8));
    return { name: s.name, origin, measured: arrow(COLOURS.meas), model: arrow(COLOURS.model), label };
  });
  return { balls, trueBalls, truthLine, ellipsoid, trail, sensors, trailPoints: [] };
}

const ballMatrix = new THREE.Matrix4();
function showChain(mesh, balls_m) {
  const n = balls_m === null ? 0 : Math.min(balls_m.length, mesh.instanceMatrix.count);
  for (let k = 0; k < n; ++k) mesh.setMatrixAt(k, ballMatrix.makeTranslation(toScene(balls_m[k])));
  mesh.count = n;
  mesh.instanceMatrix.needsUpdate = true;
  return n;
}

function showEllipsoid(mesh, shape) {
  const e = shape && shape.ellipsoid;
  mesh.visible = !!e;
  if (!e) return;
  const R = e.R, a = e.semi_axes_m.map((v) => Math.max(v * MM, 0.02));
  const basis = new THREE.Matrix4().set(
    R[0][0] * a[0], R[0][1] * a[1], R[0][2] * a[2], shape.tip_m[0] * MM,
    R[1][0] * a[0], R[1][1] * a[1], R[1][2] * a[2], shape.tip_m[1] * MM,
    R[2][0] * a[0], R[2][1] * a[1], R[2][2] * a[2], shape.tip_m[2] * MM,
    0, 0, 0, 1);
  mesh.matrix.copy(basis);
  mesh.matrixWorldNeedsUpdate = true;
}

// Points through `points_m` (m) into a Line's fixed-size position buffer.
function setLine(line, points_m) {
  const position = line.geometry.attributes.position;
  const n = Math.min(points_m.length, position.count);
  for (let i = 0; i < n; ++i) position.setXYZ(i, points_m[i][0] * MM, points_m[i][1] * MM, points_m[i][2] * MM);
  position.needsUpdate = true;
  line.geometry.setDrawRange(0, n);
  return n;
}

function updateTrail(view, t, shape) {
  const pts = view.trailPoints;
  // Time ran backwards: a restarted view (its clock starts at 0); start over.
  if (pts.length > 0 && t < pts[pts.length - 1].t) pts.length = 0;
  if (shape) pts.push({ t, p: shape.tip_m });
  while (pts.length > 0 && (pts[0].t < t - TRAIL_S || pts.length > TRAIL_CAPACITY)) pts.shift();
  return setLine(view.trail, pts.map((q) => q.p));
}

// Both arrows of every sensor on one scale: the largest field shown is
// ARROW_MAX_MM long. The scale follows a rising field at once and a falling
// one slowly (2 %/frame), so the arrows do not breathe with the noise.
let scaleUt = 0;
function showFields(view, sensors) {
  const norm = (v) => (v ? Math.hypot(v[0], v[1], v[2]) : 0);
  const maxUt = Math.max(1e-3, ...sensors.flatMap((s) => [norm(s.measured_uT), norm(s.model_uT)]));
  scaleUt = Math.max(maxUt, 0.98 * scaleUt);
  const mmPerUt = ARROW_MAX_MM / scaleUt;
  let measured = 0, model = 0;
  view.sensors.forEach((s, j) => {
    const data = sensors[j] || {};
    const set = (arrow, v) => {
      const n = norm(v);
      arrow.visible = n > 0;
      if (!arrow.visible) return 0;
      const len = Math.max(n * mmPerUt, 1);
      arrow.setDirection(new THREE.Vector3(v[0] / n, v[1] / n, v[2] / n));
      arrow.setLength(len, Math.min(3, 0.3 * len), Math.min(2, 0.2 * len));
      return 1;
    };
    measured += set(s.measured, data.measured_uT);
    model += set(s.model, data.model_uT);
  });
  return { measured, model, mmPerUt };
}

function labelFields(view, sensors) {
  view.sensors.forEach((s, j) => {
    const d = sensors[j] || {};
    const n = (v) => (v ? Math.hypot(v[0], v[1], v[2]).toFixed(1) : '-');
    const ok = d.status === 0;
    s.label.set(`${s.name} ${n(d.measured_uT)} / ${n(d.model_uT)} uT`, ok ? '#dde3ea' : '#ff6b6b');
  });
}

function fmt(v, digits, unit = '') { return v === null || v === undefined || !Number.isFinite(v) ? '-' : v.toFixed(digits) + unit; }

function updatePanel(setup, snap, mmPerUt, fps) {
  const s = snap.shape, t = snap.truth, st = snap.status;
  $('phi').textContent = `${fmt(s && s.phi_rad * DEG, 1)} / ${fmt(t && t.phi_rad * DEG, 1)} deg`;
  $('psi').textContent = `${fmt(s && s.psi_rad * DEG, 1)} / ${fmt(t && t.psi_rad * DEG, 1)} deg`;
  // The estimate's model and parameters (its own units), each with its sigma.
  $('model').textContent = s ? `${s.model} [${s.params.map((p, i) =>
    `${fmt(p, 3)}${s.params_std[i] >= 0 ? ' ± ' + fmt(s.params_std[i], 3) : ''}`).join(', ')}]` : '-';
  const e = snap.tip_error_m;
  $('tip-error').textContent = e === null ? (t ? 'no truth of this frame' : 'no truth') :
    `${fmt(e * MM, 2)} mm (${fmt(100 * e / setup.chain_length_m, 2)} % L)`;
  $('tip-sigma').textContent = s && s.ellipsoid ? s.ellipsoid.semi_axes_m.map((a) => fmt(a * MM, 2)).join(' ') + ' mm' : 'unknown';
  const low = s && s.chi < setup.chi_warn;
  $('chi').textContent = s ? `${fmt(100 * s.chi, 1)} %` : '-';
  $('chi').className = low ? 'warn' : '';
  $('status').textContent = s ? s.status_text : 'waiting for SHAPE';
  $('status').className = s && !s.usable ? 'bad' : '';
  $('rates').textContent = st ? `${fmt(st.frame_rate_hz, 0)} / ${fmt(st.estimate_rate_hz, 0)} /s` : `(no STATUS) ${fmt(snap.shape_rx_hz, 0)} /s`;
  $('latency').textContent = st ? `${fmt(st.latency_p50_us, 0)} / ${fmt(st.latency_max_us, 0)} us` : '-';
  $('seq').textContent = s ? `${s.seq}` : '-';
  $('page').textContent = `${fmt(fps, 0)} fps, stream ${fmt(setup.rate_hz, 0)} /s`;
  const warnings = [];
  if (low) warnings.push(`chi ${fmt(100 * s.chi, 1)} % < ${fmt(100 * setup.chi_warn, 0)} %: weakly observable`);
  if (st && !st.device_connected) warnings.push('device disconnected');
  if (!state.connected) warnings.push('stream lost: reconnecting');
  $('warning').textContent = warnings.join('; ');
  $('arrow-scale').textContent = `arrows: 1 mm = ${fmt(1 / mmPerUt, 1)} uT; labels |measured| / |model|`;
}

// Multisampling is free on a GPU and the most expensive thing a software
// renderer (SwiftShader: headless Chromium, a machine without a GPU) does
// here, on the cores the estimator needs: off there.
function makeRenderer() {
  const renderer = new THREE.WebGLRenderer({ antialias: true });
  const gl = renderer.getContext();
  const info = gl.getExtension('WEBGL_debug_renderer_info');
  const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
  state.renderer = name;
  if (!/swiftshader|llvmpipe|software/i.test(name)) return renderer;
  renderer.dispose();
  renderer.forceContextLoss();
  state.softwareRendering = true;
  return new THREE.WebGLRenderer({ antialias: false });
}

async function main() {
  const setup = await (await fetch('scene.json')).json();
  $('setup-name').textContent = setup.setup;
  $('source').textContent = setup.source;
  const renderer = makeRenderer();
  renderer.setPixelRatio(window.devicePixelRatio);
  renderer.setSize(window.innerWidth, window.innerHeight);
  $('scene').appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x15181d);
  const camera = new THREE.PerspectiveCamera(45, window.innerWidth / window.innerHeight, 1, 5000);
  camera.up.set(0, 0, 1);
  const base = toScene(setup.base_p_m);
  camera.position.set(130, -215, 110);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.set(-15, 10, 0.45 * base.z);  // the chain and the array, clear of the panel
  controls.update();
  controls.saveState();
  $('reset-view').onclick = () => controls.reset();
  window.addEventListener('resize', () => {
    camera.aspect = window.innerWidth / window.innerHeight;
    camera.updateProjectionMatrix();
    renderer.setSize(window.innerWidth, window.innerHeight);
  });

  const view = buildScene(scene, setup);
  state.sensors = view.sensors.length;
  const plot = new ScrollingPlot($('plot'));

  const events = new EventSource('events');
  events.onopen = () => { state.connected = true; };
  events.onerror = () => { state.connected = false; };  // EventSource reconnects by itself
  events.onmessage = (e) => { latest = JSON.parse(e.data); state.snapshots += 1; };

  let dirty = true;  // the camera moved (mouse, reset) or the window resized
  controls.addEventListener('change', () => { dirty = true; });
  window.addEventListener('resize', () => { dirty = true; });
  let fpsFrames = 0, fpsStart = performance.now(), lastLabels = 0, mmPerUt = 1;
  const frame = (now) => {
    requestAnimationFrame(frame);
    const fresh = latest !== null && latest.t_s !== drawnT;
    if (fresh) {
      const snap = latest;
      drawnT = snap.t_s;
      const s = snap.shape;
      state.chainSpheres = showChain(view.balls, s ? s.balls_m : null);
      state.trueSpheres = showChain(view.trueBalls, snap.truth ? snap.truth.balls_m : null);
      setLine(view.truthLine, snap.truth ? snap.truth.balls_m : []);
      showEllipsoid(view.ellipsoid, s);
      state.ellipsoid = view.ellipsoid.visible;
      state.trailPoints = updateTrail(view, snap.t_s, s);
      const arrows = showFields(view, snap.sensors);
      state.measuredArrows = arrows.measured;
      state.modelArrows = arrows.model;
      mmPerUt = arrows.mmPerUt;
      state.lastSeq = s ? s.seq : null;
      state.tip_m = s ? s.tip_m : null;
      state.tipErrorMm = snap.tip_error_m === null ? null : snap.tip_error_m * MM;
      state.chi = s ? s.chi : null;
      state.serverStatus = snap.status;
      plot.add(snap.t_s, state.tipErrorMm, s ? 100 * s.chi : null);
      if (now - lastLabels > LABEL_PERIOD_MS) {
        lastLabels = now;
        labelFields(view, snap.sensors);
        updatePanel(setup, snap, mmPerUt, state.fps);
        plot.draw(snap.t_s);
      }
    }
    // Drawn only when there is something new to show: a snapshot, or the
    // camera moved. The page draws at the stream's rate and idles between.
    const moved = controls.update();
    if (fresh || moved || dirty) {
      dirty = false;
      renderer.render(scene, camera);
      state.framesDrawn += 1;
      fpsFrames += 1;
    }
    if (now - fpsStart >= 1000) {
      state.fps = (1000 * fpsFrames) / (now - fpsStart);
      fpsFrames = 0;
      fpsStart = now;
    }
  };
  requestAnimationFrame(frame);
}

main().catch((e) => { state.error = String(e); $('warning').textContent = `view failed: ${e}`; });
