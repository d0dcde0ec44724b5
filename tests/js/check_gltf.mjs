// Validates a .glb with the Khronos glTF validator and loads it with three.js' GLTFLoader, the
// way a browser viewer would. Prints one JSON line; exits 1 on any validator error or load failure.
// Usage: node check_gltf.mjs FILE.glb
import fs from 'node:fs';
import validator from 'gltf-validator';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';

const file = process.argv[2];
const data = new Uint8Array(fs.readFileSync(file));
const report = await validator.validateBytes(data, { maxIssues: 100 });
const result = {
  validator_errors: report.issues.numErrors,
  validator_warnings: report.issues.numWarnings,
  messages: report.issues.messages.filter((m) => m.severity <= 1).slice(0, 10),
};
const buffer = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
new GLTFLoader().parse(buffer, '', (gltf) => {
  let meshes = 0, triangles = 0;
  gltf.scene.traverse((o) => {
    if (o.isMesh) { meshes++; triangles += o.geometry.index.count / 3; }
  });
  Object.assign(result, {
    meshes, triangles,
    animations: gltf.animations.length,
    tracks: gltf.animations.length ? gltf.animations[0].tracks.length : 0,
    duration_s: gltf.animations.length ? gltf.animations[0].duration : 0,
  });
  console.log(JSON.stringify(result));
  process.exit(result.validator_errors > 0 ? 1 : 0);
}, (e) => { console.log(JSON.stringify({ ...result, three_error: String(e) })); process.exit(1); });
