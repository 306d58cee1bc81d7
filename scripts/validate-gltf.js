// Validates GLB/glTF files with the Khronos glTF validator (npm package `gltf-validator`).
// Usage: node scripts/validate-gltf.js FILE...; exits 1 if any file has an error or a warning.
// Run by scripts/validate-gltf.sh, which installs the validator under target/.
const validator = require('gltf-validator');
const fs = require('fs');

async function main() {
  let failed = false;
  for (const file of process.argv.slice(2)) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)));
    const { numErrors, numWarnings, numInfos, numHints } = report.issues;
    console.log(`${file}: ${numErrors} errors, ${numWarnings} warnings, ${numInfos} infos, ${numHints} hints`);
    for (const m of report.issues.messages) {
      console.log(`  [${['error', 'warning', 'info', 'hint'][m.severity]}] ${m.code} ${m.pointer || ''}: ${m.message}`);
    }
    if (numErrors > 0 || numWarnings > 0) failed = true;
  }
  process.exit(failed ? 1 : 0);
}
main().catch((e) => { console.error(e); process.exit(2); });
