// Validates a .glb / .gltf file with Khronos glTF-Validator (npm package gltf-validator).
//
//   cd /tmp && npm install gltf-validator
//   NODE_PATH=/tmp/node_modules node tests/encode/validate_gltf.mjs path/to/file.glb
//
// Prints numErrors / numWarnings / numInfos / numHints and every message.
// Exit status: 0 no errors, 1 errors (or unreadable file), 2 validator not installed.
import fs from 'node:fs';
import path from 'node:path';
import { createRequire } from 'node:module';

function loadValidator() {
  // Look next to the working directory, in NODE_PATH entries, then next to this script.
  const bases = [path.join(process.cwd(), 'noop.js')];
  for (const dir of (process.env.NODE_PATH || '').split(path.delimiter).filter(Boolean)) {
    bases.push(path.join(dir, '..', 'noop.js'));
  }
  bases.push(import.meta.url);
  for (const base of bases) {
    try {
      return createRequire(base)('gltf-validator');
    } catch (e) {
      if (e.code !== 'MODULE_NOT_FOUND') throw e;
    }
  }
  return null;
}

const file = process.argv[2];
if (!file) {
  console.error('usage: node validate_gltf.mjs FILE.glb');
  process.exit(1);
}
const validator = loadValidator();
if (!validator) {
  console.error('gltf-validator not found: npm install gltf-validator and set NODE_PATH');
  process.exit(2);
}

let bytes;
try {
  bytes = new Uint8Array(fs.readFileSync(file));
} catch (e) {
  console.error(`cannot read ${file}: ${e.message}`);
  process.exit(1);
}

try {
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 200,
    externalResourceFunction: () => Promise.reject(new Error('external resources are not allowed')),
  });
  const issues = report.issues;
  console.log(`${file}: validator ${report.validatorVersion}, numErrors=${issues.numErrors} ` +
              `numWarnings=${issues.numWarnings} numInfos=${issues.numInfos} numHints=${issues.numHints}`);
  const severity = ['error', 'warning', 'info', 'hint'];
  for (const m of issues.messages) {
    console.log(`  ${severity[m.severity] ?? m.severity} ${m.code} at ${m.pointer ?? m.offset ?? ''}: ${m.message}`);
  }
  if (report.info) {
    const i = report.info;
    console.log(`  info: version ${i.version}, generator ${i.generator}, extensionsUsed ` +
                `${JSON.stringify(i.extensionsUsed || [])}, extensionsRequired ${JSON.stringify(i.extensionsRequired || [])}, ` +
                `drawCalls ${i.drawCallCount}, vertices ${i.totalVertexCount}, triangles ${i.totalTriangleCount}`);
  }
  process.exit(issues.numErrors > 0 ? 1 : 0);
} catch (e) {
  console.error(`validation failed: ${e && e.message ? e.message : e}`);
  process.exit(1);
}
