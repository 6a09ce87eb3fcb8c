#!/usr/bin/env node
// Imports sinmdm's BVH and glTF outputs with three.js under node (no browser) and checks them
// against sinmdm's own forward kinematics.
//
// Usage: node scripts/clients/three_check.mjs FILE.bvh|FILE.glb|FILE.gltf ...
// Each FILE needs FILE.fk.json beside it, written by `sinmdm inspect FILE --fk-json FILE.fk.json`
// (BVH: file units and axes; glTF: metres, Y-up — the spaces three.js shows them in).
// Checks per file: joint count, frame count, frame rate (relative 1e-4; a glTF file's also against
// the BVH of the same stem, when present), and every joint's world position on every frame within
// 1e-3 × body height. Prints one line per file; exits 1 if any
// check fails, 2 on bad usage. Needs `npm install` (three is a devDependency).
//
// Loaders: three/examples/jsm/loaders/BVHLoader.js (parse(text)) and GLTFLoader.js
// (parse(arrayBuffer)); poses are evaluated with an AnimationMixer at t = k / fps.

import { readFile } from 'node:fs/promises';
import path from 'node:path';
import * as THREE from 'three';
import { BVHLoader } from 'three/examples/jsm/loaders/BVHLoader.js';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';

const TOL = 1e-3;

function checkPositions(fk, worldAt, jointObjects) {
  // Returns the largest error over frames and joints, and where it was.
  let worst = { err: 0, frame: 0, joint: '' };
  const v = new THREE.Vector3();
  for (let f = 0; f < fk.frames; f++) {
    worldAt(f);
    for (let j = 0; j < fk.joints.length; j++) {
      jointObjects[j].getWorldPosition(v);
      const p = fk.positions[f][j];
      const e = Math.hypot(v.x - p[0], v.y - p[1], v.z - p[2]);
      if (e > worst.err) worst = { err: e, frame: f, joint: fk.joints[j] };
    }
  }
  return worst;
}

// Plays a clip once, holding the last frame (a looping action would wrap t = duration to 0).
function play(mixer, clip) {
  const action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
  action.play();
}

async function checkBvh(file, fk) {
  const text = await readFile(file, 'utf8');
  const result = new BVHLoader().parse(text);
  const bones = result.skeleton.bones.filter((b) => b.name !== 'ENDSITE');
  const clip = result.clip;
  const times = clip.tracks[0].times;
  const frames = times.length;
  const dt = frames > 1 ? times[1] - times[0] : fk.frame_time;
  const root = result.skeleton.bones[0];
  const mixer = new THREE.AnimationMixer(root);
  play(mixer, clip);
  const byName = new Map(bones.map((b) => [b.name, b]));
  const objs = fk.joints.map((n) => byName.get(n));
  const missing = fk.joints.filter((n, i) => !objs[i]);
  return {
    joints: bones.length,
    frames,
    fps: 1 / dt,
    missing,
    worst: missing.length
      ? null
      : checkPositions(fk, (f) => {
          mixer.setTime(times[f]);
          root.updateMatrixWorld(true);
        }, objs),
  };
}

async function checkGltf(file, fk) {
  const bytes = await readFile(file);
  const data = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
  const gltf = await new Promise((resolve, reject) =>
    new GLTFLoader().parse(file.endsWith('.gltf') ? bytes.toString('utf8') : data, path.dirname(file) + '/', resolve, reject),
  );
  const clip = gltf.animations[0];
  const times = clip.tracks[0].times;
  const frames = times.length;
  const dt = frames > 1 ? times[1] - times[0] : fk.frame_time;
  const scene = gltf.scene;
  const mixer = new THREE.AnimationMixer(scene);
  play(mixer, clip);
  // Joints: nodes carrying extras.joint (a renamed joint) or named like the sanitized joint.
  const find = (name) => {
    let hit = null;
    scene.traverse((o) => {
      if (!hit && o.userData && o.userData.joint === name) hit = o;
    });
    return hit || scene.getObjectByName(THREE.PropertyBinding.sanitizeNodeName(name));
  };
  const objs = fk.joints.map(find);
  const missing = fk.joints.filter((n, i) => !objs[i]);
  // Joints of the skin, End Site nodes (extras.end_site_of) not counted.
  const skinned = [];
  scene.traverse((o) => {
    if (o.isSkinnedMesh) skinned.push(o);
  });
  const skinJoints = skinned.length
    ? skinned[0].skeleton.bones.filter((b) => !(b.userData && b.userData.end_site_of)).length
    : objs.filter(Boolean).length;
  return {
    joints: skinJoints,
    frames,
    fps: 1 / dt,
    missing,
    worst: missing.length
      ? null
      : checkPositions(fk, (f) => {
          mixer.setTime(times[f]);
          scene.updateMatrixWorld(true);
        }, objs),
  };
}

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error('usage: node scripts/clients/three_check.mjs FILE.bvh|FILE.glb ...');
  process.exit(2);
}
let failures = 0;
let passes = 0;
for (const file of files) {
  const name = path.basename(file);
  try {
    const fk = JSON.parse(await readFile(file + '.fk.json', 'utf8'));
    // A glTF file's frame rate is only implied by its keyframe times: hold it to the BVH written
    // from the same motion (same stem), whose Frame Time is explicit, when there is one.
    const sibling = file.replace(/\.(glb|gltf)$/i, '.bvh') + '.fk.json';
    if (sibling !== file + '.fk.json') {
      try {
        const ref = JSON.parse(await readFile(sibling, 'utf8'));
        if (Math.abs(ref.fps - fk.fps) > 1e-4 * ref.fps) throw new Error(`the GLB's ${fk.fps} fps differ from the BVH's ${ref.fps}`);
        if (ref.frames !== fk.frames) throw new Error(`the GLB's ${fk.frames} frames differ from the BVH's ${ref.frames}`);
      } catch (e) {
        if (e.code !== 'ENOENT') throw e;
      }
    }
    const r = /\.bvh$/i.test(file) ? await checkBvh(file, fk) : await checkGltf(file, fk);
    const tol = TOL * fk.height;
    const problems = [];
    if (r.joints !== fk.joints.length) problems.push(`joints ${r.joints} != ${fk.joints.length}`);
    if (r.frames !== fk.frames) problems.push(`frames ${r.frames} != ${fk.frames}`);
    if (Math.abs(r.fps - fk.fps) > 1e-4 * fk.fps) problems.push(`fps ${r.fps} != ${fk.fps}`);
    if (r.missing.length) problems.push(`joints not found: ${r.missing.slice(0, 5).join(', ')}`);
    if (r.worst && r.worst.err > tol)
      problems.push(`position error ${r.worst.err.toExponential(2)} > ${tol.toExponential(2)} at frame ${r.worst.frame}, ${r.worst.joint}`);
    const err = r.worst ? r.worst.err : NaN;
    const line =
      `three.js ${name}: joints ${r.joints}/${fk.joints.length}, frames ${r.frames}/${fk.frames}, ` +
      `fps ${r.fps.toFixed(4)}/${fk.fps.toFixed(4)}, max position error ${err.toExponential(2)} ` +
      `(${(err / fk.height).toExponential(2)} × height)`;
    if (problems.length) {
      failures++;
      console.log(`FAIL ${line}: ${problems.join('; ')}`);
    } else {
      passes++;
      console.log(`PASS ${line}`);
    }
  } catch (e) {
    failures++;
    console.log(`FAIL three.js ${name}: ${e && e.stack ? e.stack.split('\n')[0] : e}`);
  }
}
console.log(`three.js: ${passes} passed, ${failures} failed`);
process.exit(failures ? 1 : 0);
