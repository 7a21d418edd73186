#!/usr/bin/env node
// Validates every .glb (and .gltf) under the given folders/files with the Khronos glTF validator
// (npm gltf-validator, pinned in package-lock.json) and prints one line per file plus a summary.
//
//   node tools/check/validate_gltf.mjs <folder-or-file>... [--allow CODE]... [--quiet]
//
// Exit status: 0 when no file has an error or a warning outside the accepted list; 1 otherwise;
// 2 on bad usage or when nothing was found to validate. Infos and hints are listed, never fail.
//
// Expected on Draco-compressed citylod output (infos, so they never fail):
//   UNSUPPORTED_EXTENSION  the validator cannot decode KHR_draco_mesh_compression; the Draco
//                          geometry is validated through the decoded twins that checkTileset
//                          writes (TilesetCheckOptions::writeDecodedTo, tools/check/README.md).
//   UNUSED_OBJECT          the Draco streams' bufferViews look unused to a validator that does
//                          not know the extension.
// No warning is accepted by default; pass --allow CODE to accept one on purpose.
import { readFileSync, readdirSync, statSync } from 'node:fs';
import { join, relative, extname } from 'node:path';
import { validateBytes, version } from 'gltf-validator';

const args = process.argv.slice(2);
const roots = [];
const allowed = new Set();
let quiet = false;
for (let i = 0; i < args.length; ++i) {
  if (args[i] === '--allow') allowed.add(args[++i]);
  else if (args[i] === '--quiet') quiet = true;
  else if (args[i].startsWith('--')) {
    console.error(`unknown option ${args[i]}`);
    process.exit(2);
  } else roots.push(args[i]);
}
if (roots.length === 0) {
  console.error('usage: node tools/check/validate_gltf.mjs <folder-or-file>... [--allow CODE]... [--quiet]');
  process.exit(2);
}

function collect(path, out) {
  const st = statSync(path);
  if (st.isDirectory()) {
    for (const name of readdirSync(path).sort()) collect(join(path, name), out);
  } else if (['.glb', '.gltf'].includes(extname(path).toLowerCase())) {
    out.push(path);
  }
}
const files = [];
for (const r of roots) collect(r, files);
if (files.length === 0) {
  console.error(`no .glb/.gltf files under ${roots.join(', ')}`);
  process.exit(2);
}

const severityName = ['error', 'warning', 'info', 'hint'];
let failedFiles = 0;
const totals = { errors: 0, warnings: 0, infos: 0, hints: 0 };
const codes = new Map();
for (const file of files) {
  const bytes = new Uint8Array(readFileSync(file));
  const report = await validateBytes(bytes, { uri: file, maxIssues: 0, writeTimestamp: false });
  const issues = report.issues;
  totals.errors += issues.numErrors;
  totals.warnings += issues.numWarnings;
  totals.infos += issues.numInfos;
  totals.hints += issues.numHints;
  let failing = 0;
  for (const m of issues.messages) {
    const fails = m.severity === 0 || (m.severity === 1 && !allowed.has(m.code));
    if (fails) ++failing;
    const key = `${severityName[m.severity]} ${m.code}`;
    codes.set(key, (codes.get(key) || 0) + 1);
    if (fails || !quiet) console.log(`${relative('.', file)}: ${severityName[m.severity]} ${m.code} ${m.pointer || ''} ${m.message}`);
  }
  if (failing) ++failedFiles;
  if (!quiet) console.log(`${relative('.', file)}: ${failing ? 'FAIL' : 'ok'} (${issues.numErrors} errors, ${issues.numWarnings} warnings, ${issues.numInfos} infos)`);
}
console.log(`gltf-validator ${version()}: ${files.length} files, ${failedFiles} failing; ` +
            `${totals.errors} errors, ${totals.warnings} warnings, ${totals.infos} infos, ${totals.hints} hints`);
for (const [k, n] of [...codes.entries()].sort()) console.log(`  ${k}: ${n}`);
process.exit(failedFiles ? 1 : 0);
