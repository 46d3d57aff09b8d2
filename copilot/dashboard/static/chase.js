// The trainee's chase view in three.js: the vehicle seen from behind and above, the task's path,
// the point on it where the trainee should be now, with the heading to hold there, and a line
// from the vehicle to that point.
//
// Everything flown is placed in NED metres (the stream's and /tasks/{task}/path's frame, from
// where the vehicle last armed) inside one group whose matrix turns NED into three.js's frame
// (x east, y up, z south), so positions and the attitude's Euler angles go in as MAVLink has them.
// It draws once per update (the stream's 20 Hz), not every animation frame: a software-rendered
// browser on the flight's own machine would otherwise take the CPU the co-pilot needs.

import * as THREE from "./vendor/three.module.js";

const NED_TO_SCENE = new THREE.Matrix4().set(0, 1, 0, 0, 0, 0, -1, 0, -1, 0, 0, 0, 0, 0, 0, 1);
const CHASE = { back: 6, up: 2.2, look: 5, follow: 0.2 };  // m behind, above, looked at ahead; yaw follow per update
const AHEAD_S = 8;  // s of path drawn bright from the point of now
const KEEP_M = 0.1;  // the path's tube takes a point every 0.1 m: a hover's ticks share one
const RADIAL = 6;  // sides of the path's tube
// adapt(): the resolution's floor, what a slow and a quick frame take, how often it may change, and the
// first frames it leaves alone (they compile the shaders)
const SCALE = { min: 0.4, slow_ms: 30, quick_ms: 12, every_ms: 1000, warm_frames: 5 };
const SKY = 0xdde9f5;
const GRID_M = 5, REACH_M = 80;  // the ground grid's squares; how far it reaches around the camera (the fog's end)

const wrap = (angle) => Math.atan2(Math.sin(angle), Math.cos(angle));
const snap = (metres) => GRID_M * Math.round(metres / GRID_M);

// A polyline as a three.js curve whose parameter runs evenly over its points (not its length),
// so the tube built from it has one segment per point and a point's segment is its index.
class Polyline extends THREE.Curve {
  constructor(points) {
    super();
    this.points = points;
  }

  getPoint(u, target = new THREE.Vector3()) {
    const last = this.points.length - 1, i = Math.min(Math.floor(u * last), last - 1);
    return target.lerpVectors(this.points[i], this.points[i + 1], u * last - i);
  }

  getPointAt(u, target) { return this.getPoint(u, target); }

  getTangentAt(u, target) { return this.getTangent(u, target); }
}

// The ground's grid around the camera (draw() moves it along), GRID_M squares out to REACH_M, as
// lines GRID_M long: software-rendered Chromium lost whole lines that passed behind the camera, a
// textured ground cost it 10x more, and each line it draws costs: this is the least that reads.
function grid() {
  const points = [];
  for (let a = -REACH_M; a <= REACH_M; a += GRID_M) {
    for (let b = -REACH_M; b < REACH_M; b += GRID_M) {
      points.push(a, 0, b, a, 0, b + GRID_M, b, 0, a, b + GRID_M, 0, a);
    }
  }
  const geometry = new THREE.BufferGeometry().setAttribute("position", new THREE.Float32BufferAttribute(points, 3));
  return new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ color: 0x9fb092 }));
}

function mesh(geometry, colour, options = {}) {
  return new THREE.Mesh(geometry, new THREE.MeshLambertMaterial({ color: colour, ...options }));
}

// A quadrotor in body FRD (x forward, y right, z down), the front rotors in the nose colour.
function quadrotor(colours) {
  const body = new THREE.Group();
  body.add(mesh(new THREE.BoxGeometry(0.36, 0.22, 0.1), colours.body));
  for (const sign of [1, -1]) {
    const arm = mesh(new THREE.BoxGeometry(0.78, 0.05, 0.04), colours.body);
    arm.rotation.z = sign * Math.PI / 4;
    body.add(arm);
  }
  const disc = new THREE.CylinderGeometry(0.16, 0.16, 0.03, 20).rotateX(Math.PI / 2);
  for (const [x, y] of [[1, 1], [1, -1], [-1, 1], [-1, -1]]) {
    const rotor = mesh(disc, x > 0 ? colours.nose : colours.rotor, { transparent: true, opacity: 0.85 });
    rotor.position.set(0.275 * x, 0.275 * y, -0.06);
    body.add(rotor);
  }
  body.scale.setScalar(1.4);  // a 0.8 m frame reads at a chase distance of 6 m
  return body;
}

export class ChaseView {
  // container: the element the canvas fills; colours: {path, ahead, target, body, nose, rotor} as CSS colours.
  // Throws where the browser has no WebGL.
  constructor(container, colours) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({ antialias: false });  // a software renderer pays 4x a pixel for it
    this.ratio = Math.min(window.devicePixelRatio, 2);  // pixels per CSS pixel at full resolution
    this.scale = 1;  // of that resolution, lowered while frames are slow (adapt)
    this.renderer.setPixelRatio(this.ratio);
    container.append(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(SKY);
    this.scene.fog = new THREE.Fog(SKY, 0.4 * REACH_M, REACH_M);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x7c8a6a, 2.2), new THREE.DirectionalLight(0xffffff, 1.2));
    this.camera = new THREE.PerspectiveCamera(60, 1, 0.3, 400);

    const ground = new THREE.Mesh(new THREE.PlaneGeometry(20 * REACH_M, 20 * REACH_M).rotateX(-Math.PI / 2),
      new THREE.MeshBasicMaterial({ color: 0xc9d8bd }));
    ground.position.y = -0.1;  // under the grid, far enough for the depth buffer out to the fog
    this.grid = grid();
    this.scene.add(ground, this.grid);

    this.world = new THREE.Group();  // NED from here down
    this.world.matrixAutoUpdate = false;
    this.world.matrix.copy(NED_TO_SCENE);
    this.scene.add(this.world);

    const flat = { side: THREE.DoubleSide };  // seen from above: NED's +z, their normal, points down
    const home = new THREE.Mesh(new THREE.RingGeometry(0.8, 1.0, 40), new THREE.MeshBasicMaterial({ color: 0x4f5864, ...flat }));
    home.position.z = -0.02;
    this.vehicle = quadrotor(colours);
    this.shadow = new THREE.Mesh(new THREE.CircleGeometry(0.5, 24),
      new THREE.MeshBasicMaterial({ color: 0x000000, transparent: true, opacity: 0.25, ...flat }));
    this.target = new THREE.Group();  // where the trainee should be now, and the heading to hold there
    this.target.add(mesh(new THREE.SphereGeometry(0.22, 20, 12), colours.target),
      mesh(new THREE.TorusGeometry(0.7, 0.05, 8, 40), colours.target));
    this.heading = new THREE.ArrowHelper(new THREE.Vector3(1, 0, 0), new THREE.Vector3(), 2.4, colours.target, 0.5, 0.35);
    this.target.add(this.heading);
    this.gap = new THREE.Line(new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(), new THREE.Vector3()]),
      new THREE.LineBasicMaterial({ color: colours.target }));
    this.gap.frustumCulled = false;  // its points move: the bounds three.js computed once would go stale
    this.materials = [  // the path's tube: flown, the next AHEAD_S seconds, the rest
      new THREE.MeshLambertMaterial({ color: colours.path, transparent: true, opacity: 0.2 }),
      new THREE.MeshLambertMaterial({ color: colours.ahead }),
      new THREE.MeshLambertMaterial({ color: colours.path, transparent: true, opacity: 0.7 }),
    ];
    this.path = null;
    this.world.add(home, this.vehicle, this.shadow, this.target, this.gap);
    this.vehicle.visible = this.shadow.visible = this.target.visible = this.gap.visible = false;

    this.yaw = null;  // the camera's heading, following the vehicle's
    this.frames = 0;
    this.seen = null;  // what the last update showed
    this.pending = false;
    this.took = 0;  // ms a frame holds the page, smoothed
    this.adapted = 0;  // when the scale last changed, ms
    new ResizeObserver(() => this.resize()).observe(container);
    this.resize();
  }

  resize() {
    const { clientWidth: width, clientHeight: height } = this.container;
    this.renderer.setSize(width, height);
    this.camera.aspect = width / Math.max(height, 1);
    this.camera.updateProjectionMatrix();
    this.draw();
  }

  // A task's path ({position: [[n, e, d], ...], yaw: [...], tick_s} of GET /tasks/{task}/path), or null.
  setPath(path) {
    if (this.path) {
      this.world.remove(this.path.mesh);
      this.path.mesh.geometry.dispose();
    }
    this.path = null;
    this.seen = null;
    if (path) {
      const points = [], segment = [];  // kept points; per tick, its point's index
      for (const [n, e, d] of path.position) {
        const p = new THREE.Vector3(n, e, d);
        if (!points.length || p.distanceTo(points[points.length - 1]) >= KEEP_M) points.push(p);
        segment.push(points.length - 1);
      }
      if (points.length < 2) points.push(points[0].clone().add(new THREE.Vector3(0, 0, -KEEP_M)));
      const tube = new THREE.Mesh(new THREE.TubeGeometry(new Polyline(points), points.length - 1, 0.07, RADIAL),
        this.materials);
      this.path = { mesh: tube, segment, ticks: path.position, yaw: path.yaw, ahead: Math.round(AHEAD_S / path.tick_s) };
      this.world.add(tube);
    }
    this.draw();
  }

  // vehicle: the stream's {position, attitude} or null; k: the path's tick the trainee should be at, or null.
  // Nothing is drawn again when nothing moved (a vehicle on the ground, say).
  update(vehicle, k) {
    const path = this.path, seen = JSON.stringify([vehicle?.position, vehicle?.attitude, k]);
    if (seen === this.seen) return;
    this.seen = seen;
    this.vehicle.visible = this.shadow.visible = Boolean(vehicle);
    if (vehicle) {
      const [n, e, d] = vehicle.position, [roll, pitch, yaw] = vehicle.attitude;
      this.vehicle.position.set(n, e, d);
      this.vehicle.rotation.set(roll, pitch, yaw, "ZYX");  // body FRD to NED, as MAVLink's Euler angles
      this.shadow.position.set(n, e, -0.02);
      this.yaw = this.yaw === null ? yaw : this.yaw + CHASE.follow * wrap(yaw - this.yaw);
    }
    const shown = Boolean(path && k !== null);
    this.target.visible = shown;
    this.gap.visible = shown && Boolean(vehicle);
    if (shown) {
      this.target.position.set(...path.ticks[k]);
      this.heading.setDirection(new THREE.Vector3(Math.cos(path.yaw[k]), Math.sin(path.yaw[k]), 0));
      if (vehicle) this.gap.geometry.setFromPoints([this.vehicle.position, this.target.position]);
    }
    if (path) this.colourPath(shown ? k : 0);
    this.draw();
  }

  // Flown / ahead / later as three index ranges of the tube (RADIAL * 6 indices per segment).
  colourPath(k) {
    const { mesh: tube, segment, ahead } = this.path, per = RADIAL * 6, last = segment.length - 1;
    const now = segment[k] * per, until = segment[Math.min(k + ahead, last)] * per;
    const geometry = tube.geometry, total = geometry.index.count;
    geometry.clearGroups();
    geometry.addGroup(0, now, 0);
    geometry.addGroup(now, Math.max(until - now, per), 1);
    geometry.addGroup(Math.max(until, now + per), total, 2);
  }

  // Place the camera behind the vehicle along its heading and draw, once per animation frame at most.
  draw() {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      const start = performance.now();
      const at = this.vehicle.visible ? this.vehicle.position : new THREE.Vector3(0, 0, 0);
      const yaw = this.yaw ?? 0, forward = new THREE.Vector3(Math.cos(yaw), Math.sin(yaw), 0);
      const eye = at.clone().addScaledVector(forward, -CHASE.back).add(new THREE.Vector3(0, 0, -CHASE.up));
      const look = at.clone().addScaledVector(forward, CHASE.look);
      this.world.updateMatrixWorld(true);
      this.camera.position.copy(this.world.localToWorld(eye));
      this.camera.lookAt(this.world.localToWorld(look));
      this.grid.position.set(snap(this.camera.position.x), 0, snap(this.camera.position.z));
      this.renderer.render(this.scene, this.camera);
      this.container.dataset.frames = String(++this.frames);
      setTimeout(() => this.adapt(performance.now() - start));  // runs once the frame has been handed on
    });
  }

  // A frame that held the page long (a software renderer, a busy machine) lowers the resolution,
  // down to SCALE.min; quick ones raise it again. So the view keeps up with the stream, sharper or
  // blurrier, rather than falling behind it and taking the CPU the co-pilot needs.
  adapt(took) {
    if (this.frames <= SCALE.warm_frames) return;
    this.took += 0.2 * (took - this.took);
    const now = performance.now();
    if (now - this.adapted < SCALE.every_ms) return;
    const scale = this.took > SCALE.slow_ms ? Math.max(SCALE.min, this.scale * 0.8)
      : this.took < SCALE.quick_ms ? Math.min(1, this.scale * 1.1) : this.scale;
    if (scale === this.scale) return;
    this.scale = scale;
    this.adapted = now;
    this.renderer.setPixelRatio(this.ratio * scale);
    this.renderer.setSize(this.container.clientWidth, this.container.clientHeight);  // clears the canvas
    this.container.dataset.scale = scale.toFixed(2);
    this.draw();
  }
}
