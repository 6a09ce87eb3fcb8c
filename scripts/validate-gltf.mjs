#!/usr/bin/env node
// Validates glTF 2.0 files (.glb or .gltf) with the Khronos glTF-Validator (npm `gltf-validator`).
//
// Usage: node scripts/validate-gltf.mjs FILE...
// Prints one line per file with the number of errors, warnings, infos and hints, then each error
// and warning (code, pointer, message). Exits 1 if any file has an error or cannot be validated,
// 2 on bad usage. Install the validator first: `npm install` (package.json) at the repository root.

import { readFile } from 'node:fs/promises';
import path from 'node:path';
import { createRequire } from 'node:module';

const require = createRequire(import.meta.url);
let validator;
try {
  validator = require('gltf-validator');
} catch (e) {
  console.error('gltf-validator is not installed: run `npm install gltf-validator` at the repository root');
  process.exit(2);
}

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error('usage: node scripts/validate-gltf.mjs FILE...');
  process.exit(2);
}

let failed = false;
for (const file of files) {
  try {
    const data = new Uint8Array(await readFile(file));
    const report = await validator.validateBytes(data, {
      uri: path.basename(file),
      maxIssues: 0,
      writeTimestamp: false,
      // External buffers (a .bin next to a .gltf) are loaded relative to the file.
      externalResourceFunction: async (uri) =>
        new Uint8Array(await readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)))),
    });
    const i = report.issues;
    console.log(
      `${file}: ${i.numErrors} errors, ${i.numWarnings} warnings, ${i.numInfos} infos, ${i.numHints} hints`,
    );
    for (const m of i.messages) {
      // severity: 0 error, 1 warning, 2 info, 3 hint
      if (m.severity <= 1) {
        const kind = m.severity === 0 ? 'error' : 'warning';
        console.log(`  ${kind} ${m.code} at ${m.pointer ?? '-'}: ${m.message}`);
      }
    }
    if (i.numErrors > 0) failed = true;
  } catch (e) {
    console.log(`${file}: could not be validated: ${e}`);
    failed = true;
  }
}
process.exit(failed ? 1 : 0);
