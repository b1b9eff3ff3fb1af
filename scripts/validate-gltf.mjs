#!/usr/bin/env node
// Runs the Khronos glTF validator on each file given and prints its issue counts and messages.
// Exits 1 if any file has an error (warnings, infos and hints are printed but allowed), 2 on bad usage.
//
//   npm ci && node scripts/validate-gltf.mjs target/test-artifacts/export_sample.glb

import { readFile } from 'node:fs/promises';
import path from 'node:path';
import * as validator from 'gltf-validator';

const SEVERITY = ['error', 'warning', 'info', 'hint'];

async function validate(file) {
  const bytes = new Uint8Array(await readFile(file));
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    // Print every issue: a truncated list could hide the one error that matters.
    maxIssues: 0,
    externalResourceFunction: (uri) =>
      readFile(path.resolve(path.dirname(file), decodeURIComponent(uri))).then((b) => new Uint8Array(b)),
  });
  const { numErrors, numWarnings, numInfos, numHints, messages } = report.issues;
  console.log(
    `${file}: ${numErrors} errors, ${numWarnings} warnings, ${numInfos} infos, ${numHints} hints ` +
      `(validator ${report.validatorVersion}, ${bytes.length} bytes)`,
  );
  for (const m of messages) {
    console.log(`  ${SEVERITY[m.severity] ?? m.severity} ${m.code} at ${m.pointer ?? m.offset ?? '-'}: ${m.message}`);
  }
  return numErrors;
}

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error('usage: node scripts/validate-gltf.mjs FILE.glb|FILE.gltf...');
  process.exit(2);
}
let failed = 0;
for (const file of files) {
  try {
    if ((await validate(file)) > 0) failed += 1;
  } catch (err) {
    console.error(`${file}: could not validate: ${err}`);
    failed += 1;
  }
}
console.log(`${files.length - failed} of ${files.length} file(s) passed`);
process.exit(failed > 0 ? 1 : 0);
