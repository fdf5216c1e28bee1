// The three.js view: ground grid, one skeleton per character, footprints and a following camera.

import * as THREE from "three";

// One colour per character, by id; distinct on the dark background.
export const PALETTE = [
  "#4fc3f7", "#ffb74d", "#81c784", "#f06292", "#ba68c8", "#fff176", "#4db6ac", "#e57373",
  "#9575cd", "#aed581", "#ff8a65", "#64b5f6", "#dce775", "#f48fb1", "#4dd0e1", "#a1887f",
];

export function colourOf(id) {
  return PALETTE[((id % PALETTE.length) + PALETTE.length) % PALETTE.length];
}

const BACKGROUND = 0x1b1f24;
const GROUND = 0x2a2f36;
const FOOTPRINT = 0x0b0d10;
const GRID_COLOUR = 0x4a525c;
const GRID_SIZE = 80; // m; the fog hides it well before its edge
const BONE_RADIUS = 0.022;
const JOINT_RADIUS = 0.032;
const HEAD_RADIUS = 0.09;

// Footprints: a foot is in contact when it is this close to the lowest height that character's
// toes have reached and moves slower than this over the ground; the thresholds to leave contact
// are looser, so that a foot jittering at the edge does not print twice.
const CONTACT_HEIGHT = 0.06;
const CONTACT_SPEED = 0.3;
const RELEASE_HEIGHT = 0.08;
const RELEASE_SPEED = 0.5;
const FOOTPRINTS_KEPT = 60;
const FOOT_LENGTH = 0.24;
const FOOT_WIDTH = 0.1;
// A root that moves farther than this between two frames is a new character under an old id
// (after a reset): its footprints start again.
const JUMP = 1.0;

// Camera offset in the followed character's heading frame (x left, z forward): behind and to the
// side, a little above the head, far enough that a 1.7 m figure fills about half the view's height.
const CAMERA_OFFSET = new THREE.Vector3(-2.6, 1.4, -3.2);
const LOOK_HEIGHT = 0.9;
// Time constants of the camera's smoothing, in seconds.
const FOLLOW_TAU = 0.35;
const HEADING_TAU = 1.5;

// A GridHelper of 1 m cells, but drawn as one segment per cell side rather than one line across the
// whole grid: a software renderer (SwiftShader, what headless Chromium uses without a GPU) drops a
// line that passes behind the camera, which took every grid line near the viewer with it.
function groundGrid(size, colour) {
  const half = size / 2;
  const vertices = [];
  for (let i = -half; i <= half; i++) {
    for (let k = -half; k < half; k++) {
      vertices.push(k, 0, i, k + 1, 0, i); // along x
      vertices.push(i, 0, k, i, 0, k + 1); // along z
    }
  }
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.Float32BufferAttribute(vertices, 3));
  return new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ color: colour }));
}

// The joints the view treats specially, looked up by name in the hello's joint_names.
export function skeletonInfo(jointNames, parents) {
  const find = (...names) => {
    for (const name of names) {
      const i = jointNames.indexOf(name);
      if (i >= 0) return i;
    }
    return -1;
  };
  const feet = [];
  for (const side of ["l", "r"]) {
    const toe = find(`${side}toes`, `${side}foot`);
    const ankle = find(`${side}foot`);
    if (toe >= 0) feet.push({ toe, ankle: ankle !== toe ? ankle : -1 });
  }
  return {
    parents,
    bones: parents.map((p, j) => [p, j]).filter(([p]) => p >= 0),
    head: find("head"),
    neck: find("upperneck", "lowerneck", "thorax"),
    feet,
  };
}

export class View {
  constructor(canvas) {
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(BACKGROUND);
    // Fog hides the grid's edge, which follows the camera, and makes the ground look endless.
    this.scene.fog = new THREE.Fog(BACKGROUND, 12, 34);
    this.camera = new THREE.PerspectiveCamera(45, 1, 0.05, 200);
    this.camera.position.copy(CAMERA_OFFSET);
    this.lookAt = new THREE.Vector3(0, LOOK_HEIGHT, 0);
    this.camera.lookAt(this.lookAt);
    this.cameraHeading = null;

    this.scene.add(new THREE.HemisphereLight(0xdde6ff, 0x30281f, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.8);
    sun.position.set(3, 8, 2);
    this.scene.add(sun);

    const ground = new THREE.Mesh(
      new THREE.PlaneGeometry(400, 400),
      new THREE.MeshLambertMaterial({ color: GROUND }),
    );
    ground.rotation.x = -Math.PI / 2;
    ground.position.y = -0.002;
    this.ground = ground;
    this.scene.add(ground);
    // Moved in whole cells to stay under the camera, so that it looks endless.
    this.grid = groundGrid(GRID_SIZE, GRID_COLOUR);
    this.scene.add(this.grid);

    this.ring = new THREE.Mesh(
      new THREE.RingGeometry(0.38, 0.45, 48),
      new THREE.MeshBasicMaterial({ color: 0xffffff, transparent: true, opacity: 0.55 }),
    );
    this.ring.rotation.x = -Math.PI / 2;
    this.ring.position.y = 0.004;
    this.ring.visible = false;
    this.scene.add(this.ring);

    this.geometries = {
      bone: new THREE.CylinderGeometry(BONE_RADIUS, BONE_RADIUS, 1, 6, 1, true),
      joint: new THREE.SphereGeometry(JOINT_RADIUS, 8, 6),
      head: new THREE.SphereGeometry(HEAD_RADIUS, 16, 12),
      footprint: new THREE.CircleGeometry(0.5, 20),
    };
    this.footprintMaterial = new THREE.MeshBasicMaterial({ color: 0xffffff });
    this.info = null;
    this.characters = new Map();
    this.unposed = null; // the latest frame, until a render has posed its skeletons
    this.warnedJoints = false;

    this.resize();
    window.addEventListener("resize", () => this.resize());
  }

  resize() {
    const w = window.innerWidth, h = window.innerHeight;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
  }

  setSkeleton(jointNames, parents) {
    this.clear();
    this.info = skeletonInfo(jointNames, parents);
  }

  // Removes every character and its footprints (a new session, or a reset).
  clear() {
    for (const id of [...this.characters.keys()]) this.remove(id);
    this.unposed = null;
  }

  remove(id) {
    const character = this.characters.get(id);
    if (!character) return;
    this.scene.remove(character.group, character.footprints);
    character.material.dispose();
    for (const mesh of [character.bones, character.spheres, character.footprints]) mesh.dispose();
    this.characters.delete(id);
  }

  // Keeps only the characters whose ids are in `ids`.
  retain(ids) {
    for (const id of [...this.characters.keys()]) if (!ids.has(id)) this.remove(id);
  }

  character(id) {
    let character = this.characters.get(id);
    if (character) return character;
    const joints = this.info.parents.length;
    const material = new THREE.MeshLambertMaterial({ color: colourOf(id) });
    const bones = new THREE.InstancedMesh(this.geometries.bone, material, this.info.bones.length);
    const spheres = new THREE.InstancedMesh(this.geometries.joint, material, joints);
    const head = new THREE.Mesh(this.geometries.head, material);
    head.visible = false;
    for (const mesh of [bones, spheres]) {
      mesh.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
      // The instances move every frame; their bounds at creation would cull them wrongly.
      mesh.frustumCulled = false;
    }
    const group = new THREE.Group();
    group.add(bones, spheres, head);
    const footprints = new THREE.InstancedMesh(this.geometries.footprint, this.footprintMaterial, FOOTPRINTS_KEPT);
    footprints.count = 0;
    footprints.frustumCulled = false;
    // Colours exist from the start, so the material is built for them once.
    const ground = new THREE.Color(GROUND);
    for (let i = 0; i < FOOTPRINTS_KEPT; i++) footprints.setColorAt(i, ground);
    this.scene.add(group, footprints);
    character = {
      group, bones, spheres, head, material, footprints,
      root: new THREE.Vector3(),
      heading: 0,
      lowestToe: Infinity,
      // per foot: in contact or not, where its toe was in the last frame and at its last print
      feet: this.info.feet.map(() => ({ contact: false, x: 0, z: 0, printX: Infinity, printZ: Infinity })),
      lastFrame: null,
      printed: 0, // footprints ever dropped; the newest sits at (printed - 1) % FOOTPRINTS_KEPT
    };
    this.characters.set(id, character);
    return character;
  }

  clearFootprints(character) {
    character.printed = 0;
    character.footprints.count = 0;
    character.lowestToe = Infinity;
    character.lastFrame = null;
    for (const foot of character.feet) Object.assign(foot, { contact: false, printX: Infinity, printZ: Infinity });
  }

  // Takes one frame from the server: drops footprints, and keeps the frame for the next render.
  // Called for every frame received, so that no contact is missed between two renders; the
  // skeletons are posed only when drawn, once per render however many frames came in between.
  update(frame, fps) {
    if (!this.info) return;
    if (frame.jointCount !== this.info.parents.length) {
      if (!this.warnedJoints) console.warn(`motionmanifold: frames have ${frame.jointCount} joints, the hello ${this.info.parents.length}`);
      this.warnedJoints = true;
      return;
    }
    const seen = new Set();
    for (const record of frame.characters) {
      seen.add(record.id);
      const character = this.character(record.id);
      const p = record.positions;
      if (character.lastFrame !== null && Math.hypot(p[0] - character.root.x, p[2] - character.root.z) > JUMP) {
        this.clearFootprints(character);
      }
      character.root.fromArray(p, 0);
      character.heading = record.heading;
      const dt = character.lastFrame === null ? 0 : (frame.frame - character.lastFrame) / fps;
      character.lastFrame = frame.frame;
      this.stepFootprints(character, record, dt);
    }
    this.retain(seen);
    this.unposed = frame;
  }

  pose(character, record) {
    const p = record.positions;
    const { bones, parents, head, neck } = this.info;
    const a = new THREE.Vector3(), b = new THREE.Vector3(), dir = new THREE.Vector3();
    const up = new THREE.Vector3(0, 1, 0);
    const q = new THREE.Quaternion(), s = new THREE.Vector3(), m = new THREE.Matrix4();
    for (let j = 0; j < parents.length; j++) {
      m.makeTranslation(p[3 * j], p[3 * j + 1], p[3 * j + 2]);
      character.spheres.setMatrixAt(j, m);
    }
    bones.forEach(([parent, child], i) => {
      a.fromArray(p, 3 * parent);
      b.fromArray(p, 3 * child);
      dir.subVectors(b, a);
      const length = dir.length();
      // Zero-length bones (CMU's hip joints sit on the root) get a zero-scale instance.
      if (length < 1e-6) q.identity();
      else q.setFromUnitVectors(up, dir.divideScalar(length));
      s.set(1, length, 1);
      m.compose(a.add(b).multiplyScalar(0.5), q, s);
      character.bones.setMatrixAt(i, m);
    });
    character.bones.instanceMatrix.needsUpdate = true;
    character.spheres.instanceMatrix.needsUpdate = true;

    // The skeleton ends at the base of the skull; a sphere a head's radius beyond it, along the
    // neck, reads as a head.
    if (head >= 0 && neck >= 0) {
      a.fromArray(p, 3 * neck);
      b.fromArray(p, 3 * head);
      dir.subVectors(b, a).normalize();
      character.head.position.copy(b).addScaledVector(dir, HEAD_RADIUS * 0.9);
      character.head.visible = true;
    }
  }

  stepFootprints(character, record, dt) {
    const p = record.positions;
    this.info.feet.forEach((foot, k) => {
      const state = character.feet[k];
      const x = p[3 * foot.toe], y = p[3 * foot.toe + 1], z = p[3 * foot.toe + 2];
      character.lowestToe = Math.min(character.lowestToe, y);
      // dt is 0 for a character's first frame, and for a repeated frame (while paused): no
      // speed can be measured then, and the foot keeps its state.
      if (dt > 0) {
        const speed = Math.hypot(x - state.x, z - state.z) / dt;
        const height = y - character.lowestToe;
        if (!state.contact && height < CONTACT_HEIGHT && speed < CONTACT_SPEED) {
          state.contact = true;
          // A foot that lands again where it left (a shuffle, a stumble) makes no second print.
          if (Math.hypot(x - state.printX, z - state.printZ) > FOOT_LENGTH / 2) {
            this.dropFootprint(character, p, foot, record.heading);
            state.printX = x;
            state.printZ = z;
          }
        } else if (state.contact && (height > RELEASE_HEIGHT || speed > RELEASE_SPEED)) {
          state.contact = false;
        }
      }
      state.x = x;
      state.z = z;
    });
  }

  dropFootprint(character, p, foot, heading) {
    // Centred between ankle and toe where both are known: the sole, not the ball of the foot.
    let x = p[3 * foot.toe], z = p[3 * foot.toe + 2];
    if (foot.ankle >= 0) {
      x = 0.5 * (x + p[3 * foot.ankle]);
      z = 0.5 * (z + p[3 * foot.ankle + 2]);
    }
    const m = new THREE.Matrix4().compose(
      new THREE.Vector3(x, 0.002, z),
      // Lay the circle flat, then turn its long axis (local y, stretched) to the heading (0 faces +z).
      new THREE.Quaternion().setFromEuler(new THREE.Euler(-Math.PI / 2, heading + Math.PI, 0, "YXZ")),
      new THREE.Vector3(FOOT_WIDTH, FOOT_LENGTH, 1),
    );
    const prints = character.footprints;
    prints.setMatrixAt(character.printed % FOOTPRINTS_KEPT, m);
    character.printed++;
    prints.count = Math.min(character.printed, FOOTPRINTS_KEPT);
    prints.instanceMatrix.needsUpdate = true;
    // Older prints fade into the ground: colour by age, newest darkest.
    const ground = new THREE.Color(GROUND), dark = new THREE.Color(FOOTPRINT), colour = new THREE.Color();
    for (let age = 0; age < prints.count; age++) {
      const slot = (character.printed - 1 - age + FOOTPRINTS_KEPT) % FOOTPRINTS_KEPT;
      colour.lerpColors(dark, ground, age / FOOTPRINTS_KEPT);
      prints.setColorAt(slot, colour);
    }
    prints.instanceColor.needsUpdate = true;
  }

  // Follows the selected character, else the centroid of all; dt in seconds since the last render.
  render(selectedId, dt) {
    if (this.unposed) {
      for (const record of this.unposed.characters) {
        const character = this.characters.get(record.id);
        if (character) this.pose(character, record);
      }
      this.unposed = null;
    }
    const followed = this.characters.get(selectedId);
    const target = new THREE.Vector3();
    let heading = null;
    if (followed) {
      target.copy(followed.root);
      heading = followed.heading;
    } else if (this.characters.size > 0) {
      for (const c of this.characters.values()) target.add(c.root);
      target.divideScalar(this.characters.size);
    }
    this.ring.visible = Boolean(followed);
    if (followed) this.ring.position.set(followed.root.x, this.ring.position.y, followed.root.z);

    if (heading !== null) {
      if (this.cameraHeading === null) this.cameraHeading = heading;
      // Turn the shorter way round.
      const delta = Math.atan2(Math.sin(heading - this.cameraHeading), Math.cos(heading - this.cameraHeading));
      this.cameraHeading += delta * (1 - Math.exp(-dt / HEADING_TAU));
    }
    const offset = CAMERA_OFFSET.clone().applyAxisAngle(new THREE.Vector3(0, 1, 0), this.cameraHeading ?? 0);
    const look = new THREE.Vector3(target.x, LOOK_HEIGHT, target.z);
    const k = 1 - Math.exp(-dt / FOLLOW_TAU);
    this.lookAt.lerp(look, k);
    this.camera.position.lerp(look.clone().add(offset), k);
    this.camera.lookAt(this.lookAt);

    this.grid.position.set(Math.round(this.lookAt.x), 0, Math.round(this.lookAt.z));
    this.ground.position.set(this.lookAt.x, this.ground.position.y, this.lookAt.z);
    this.renderer.render(this.scene, this.camera);
  }
}
