// node shrink_bounds.mjs IN_TILESET_DIR OUT_DIR [FACTOR]: copies a tileset with its root bounding
// box's half-axes scaled by FACTOR (default 0.5), so that vertices lie outside it. The browser test
// runs on the copy expecting TilesetValidationPlugin's warning: proof that the check is live.
import { cpSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';

const [inDir, outDir, factorArg] = process.argv.slice(2);
const factor = Number(factorArg || 0.5);
rmSync(outDir, { recursive: true, force: true });
cpSync(inDir, outDir, { recursive: true, dereference: true });
const path = join(outDir, 'tileset.json');
const tileset = JSON.parse(readFileSync(path, 'utf8'));
const box = tileset.root.boundingVolume.box;
if (!box) throw new Error('root has no box bounding volume');
for (let i = 3; i < 12; i++) box[i] *= factor;
delete tileset.root.content?.boundingVolume;
writeFileSync(path, JSON.stringify(tileset, null, 2));
console.log(`root box half-axes scaled by ${factor}: ${path}`);
