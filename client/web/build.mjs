// Builds the web viewer into OUT_DIR (default: dist/ beside this file):
//   OUT_DIR/index.html                     served by cambiumd at /
//   OUT_DIR/ui/app-<hash>.js, app-<hash>.css   the esbuild bundle (three.js included)
//   OUT_DIR/ui/draco-<hash>/draco_wasm_wrapper.js, draco_decoder.wasm
//                                          the Draco decoder from the draco3d package
//   OUT_DIR/ui/icon-<hash>.svg
// Every file under ui/ has a content hash in its path, so cambiumd serves them immutable;
// index.html names them and is revalidated by ETag.
//
// usage: node build.mjs [OUT_DIR] [--node-modules DIR]
//   --node-modules: where `npm ci` put the packages (the CMake build installs them in the
//   build tree, not beside the sources).
import { createHash } from 'node:crypto';
import fs from 'node:fs';
import path from 'node:path';
import { createRequire } from 'node:module';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const args = process.argv.slice(2);
let out = path.join(here, 'dist');
let modules = path.join(here, 'node_modules');
for (let i = 0; i < args.length; ++i) {
  if (args[i] === '--node-modules') modules = path.resolve(args[++i]);
  else out = path.resolve(args[i]);
}
const require = createRequire(path.join(modules, 'noop.js'));
const esbuild = require('esbuild');

const hash = (buf) => createHash('sha256').update(buf).digest('hex').slice(0, 12);

fs.rmSync(out, { recursive: true, force: true });
fs.mkdirSync(path.join(out, 'ui'), { recursive: true });

const result = await esbuild.build({
  entryPoints: { app: path.join(here, 'src', 'main.js') },
  bundle: true,
  format: 'esm',
  target: ['es2022'],
  minify: true,
  sourcemap: false,
  legalComments: 'eof',
  nodePaths: [modules],
  entryNames: '[name]-[hash]',
  assetNames: '[name]-[hash]',
  outdir: path.join(out, 'ui'),
  metafile: true,
  logLevel: 'warning',
});

const outputs = Object.keys(result.metafile.outputs).map((p) => path.relative(path.join(out, 'ui'), path.resolve(p)));
const js = outputs.find((p) => p.endsWith('.js'));
const css = outputs.find((p) => p.endsWith('.css'));
if (!js || !css) throw new Error(`esbuild wrote no app bundle: ${outputs.join(', ')}`);

// The decoder: draco3d's WebAssembly build and its Emscripten wrapper (which runs in a
// browser worker as well as in Node). DRACOLoader fetches both from setDecoderPath().
const draco = path.join(modules, 'draco3d');
const wrapper = fs.readFileSync(path.join(draco, 'draco_decoder_nodejs.js'));
const wasm = fs.readFileSync(path.join(draco, 'draco_decoder.wasm'));
const dracoDir = `draco-${hash(Buffer.concat([wrapper, wasm]))}`;
fs.mkdirSync(path.join(out, 'ui', dracoDir));
fs.writeFileSync(path.join(out, 'ui', dracoDir, 'draco_wasm_wrapper.js'), wrapper);
fs.writeFileSync(path.join(out, 'ui', dracoDir, 'draco_decoder.wasm'), wasm);

const icon = fs.readFileSync(path.join(here, 'src', 'icon.svg'));
const iconName = `icon-${hash(icon)}.svg`;
fs.writeFileSync(path.join(out, 'ui', iconName), icon);

const versions = {
  three: JSON.parse(fs.readFileSync(path.join(modules, 'three', 'package.json'), 'utf8')).version,
  draco3d: JSON.parse(fs.readFileSync(path.join(draco, 'package.json'), 'utf8')).version,
};
let html = fs.readFileSync(path.join(here, 'src', 'index.html'), 'utf8');
const subst = {
  '%APP_JS%': `/ui/${js}`,
  '%APP_CSS%': `/ui/${css}`,
  '%ICON%': `/ui/${iconName}`,
  '%DRACO_PATH%': `/ui/${dracoDir}/`,
  '%VERSIONS%': `three ${versions.three}, draco3d ${versions.draco3d}`,
};
for (const [k, v] of Object.entries(subst)) {
  if (!html.includes(k)) throw new Error(`index.html lacks ${k}`);
  html = html.replaceAll(k, v);
}
fs.writeFileSync(path.join(out, 'index.html'), html);

const files = [];
const walk = (dir) => {
  for (const e of fs.readdirSync(dir, { withFileTypes: true })) {
    const p = path.join(dir, e.name);
    if (e.isDirectory()) walk(p);
    else files.push([path.relative(out, p), fs.statSync(p).size]);
  }
};
walk(out);
for (const [p, n] of files.sort()) console.log(`web viewer: ${p} ${n} bytes`);
