// Runs a wasm32-wasip1 program (a test binary that cargo passes with its
// arguments) in node's WASI; exits with its status.
//
//   node [--experimental-wasm-relaxed-simd] wasi_run.mjs PROGRAM.wasm [ARGS...]

import { readFile } from 'node:fs/promises';
import { WASI } from 'node:wasi';

const [program, ...args] = process.argv.slice(2);
const wasi = new WASI({ version: 'preview1', args: [program, ...args], env: process.env, returnOnExit: true });
const module = await WebAssembly.compile(await readFile(program));
const instance = await WebAssembly.instantiate(module, wasi.getImportObject());
process.exitCode = wasi.start(instance);
